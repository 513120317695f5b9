"""LightningDataModules over dataset caches (frames, crops, sequences, meta splits)."""
