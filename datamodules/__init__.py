"""LightningDataModules over dataset caches."""

from datamodules.demonstrations import DemonstrationDataModule

__all__ = ["DemonstrationDataModule"]
