"""Dataset cache: format, generation, reading, inspection (NumPy + the simulator)."""
