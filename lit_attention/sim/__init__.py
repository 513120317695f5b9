"""Simulation layer: NumPy + PyBullet only (never torch or Lightning).

A :class:`~lit_attention.sim.task.Task` describes a task; ``make_env(task)`` builds its
environment.
"""
