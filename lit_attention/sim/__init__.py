"""Simulation layer: NumPy + PyBullet only (never torch or Lightning)."""
