"""``KeypointTracks``: the best keypoints of a deep spatial autoencoder drawn over one held-out
demonstration after every validation epoch (thesis fig. 6.1), to TensorBoard and as PNG."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch

from callbacks.folders import run_folder
from lit_attention import keys
from lit_attention.data.cache import open_dataset
from lit_attention.data.splits import TRAIN_BLOCK, split_demos
from lit_attention.data.writing import write_png
from lit_attention.eval.visualise import keypoint_tracks
from lit_attention.preprocess import network_inputs

TAG = "val/keypoint_tracks"


class KeypointTracks(L.Callback):
    """Draws the ``shown`` keypoints closest to the target over the first frames' demonstration
    of the validation split: the model's ``keypoints_px(images)`` gives ``(B, k, 2)`` pixels
    and its ``keypoint_distances`` (per keypoint, from the last validation) ranks them.

    Args:
        shown: how many keypoints to draw (thesis fig. 6.1: three).
        demo: which demonstration of the dataset to draw (default: the first of the
            validation split, ``None``).
        data_root: the dataset; the CLI sets the DataModule's root.
    """

    def __init__(self, shown: int = 3, demo: int | None = None, data_root: str | None = None):
        if shown < 1:
            raise ValueError(f"shown must be at least 1, got {shown}")
        self.shown = shown
        self.demo = demo
        self.data_root = data_root
        self.frames: np.ndarray | None = None
        self.folder: str | None = None

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        self.folder = run_folder(trainer)  # a collective call under DDP: every rank asks
        if self.data_root is None:
            raise ValueError("KeypointTracks needs data_root, the dataset to draw from")
        dataset = open_dataset(self.data_root, verify=False)
        slices = dataset.demo_slices()
        # the split is cut from the generated demonstrations; DAgger's follow them in training
        first_validation = split_demos(dataset.base_demos, TRAIN_BLOCK)[1].start
        index = first_validation if self.demo is None else self.demo
        if not 0 <= index < len(slices):
            raise ValueError(f"demo {index} is not in the dataset's 0..{len(slices) - 1}")
        self.frames = np.asarray(dataset.arrays[keys.IMAGE][slices[index]])
        self.pixels = np.asarray(dataset.arrays[keys.TARGET_PIXEL][slices[index]])

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        distances = pl_module.keypoint_distances  # None until a validation ranked them
        if trainer.sanity_checking or not trainer.is_global_zero or distances is None:
            return
        spec = pl_module.input_spec
        inputs = network_inputs(self.frames, self.pixels, np.zeros((len(self.frames), 6)), spec)
        images = torch.from_numpy(inputs[keys.INPUT]).to(pl_module.device)
        was_training = pl_module.training
        pl_module.eval()
        with torch.no_grad():
            pixels = pl_module.keypoints_px(images).cpu().numpy()  # (T, k, 2) in input pixels
        pl_module.train(was_training)
        best = np.argsort(distances.cpu().numpy())[: self.shown]
        scale = np.array([self.frames.shape[2] / spec.width, self.frames.shape[1] / spec.height])
        tracks = pixels[:, best].transpose(1, 0, 2) * scale  # pixels of the stored frames
        figure = keypoint_tracks(self.frames[0], tracks)
        experiment = getattr(trainer.logger, "experiment", None)
        if hasattr(experiment, "add_image"):
            experiment.add_image(TAG, figure, trainer.current_epoch, dataformats="HWC")
        if self.folder:
            path = Path(self.folder) / "keypoints" / f"epoch_{trainer.current_epoch:04d}.png"
            write_png(path, figure)
