"""The heuristic crop location (thesis chapter 6): hard attention whose window follows one
keypoint of a frozen deep spatial autoencoder instead of the simulator's target pixel.

The crop net is :class:`HardAttentionPolicy`'s; only where the window goes changes, in
training (the DataModule asks :meth:`HeuristicCropPolicy.window_centres` for every cached
frame) and in closed loop alike. The DSAE's weights travel in the policy's checkpoint.
"""

from __future__ import annotations

import numpy as np
import torch

from lit_attention.models.base import LEARNING_RATE
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.nn.dsae import keypoint_pixels
from lit_attention.nn.frozen import dsae_latents, frozen_dsae
from lit_attention.preprocess import BASE_SIZE


class HeuristicCropPolicy(HardAttentionPolicy):
    """Hard attention whose window follows keypoint ``feature_index`` of a frozen DSAE instead
    of the simulator's target pixel (thesis chapter 6, the heuristic crop location): the crop
    net is the same, the window is found automatically in training and at test time.

    Args:
        dsae_checkpoint: checkpoint of a trained ``DeepSpatialAutoencoder``.
        feature_index: which keypoint centres the window (0..k-1; chosen by
            ``lit-attention sweep feature-index``).
        keypoints: the DSAE's number of keypoints (``None``: the checkpoint's).
        window_width, window_height, encoding, pe_levels, lr, weight_decay, align_weight,
        channels_last: as for ``HardAttentionPolicy``.
        dsae: the DSAE's architecture, as for ``KeypointPolicy`` (not a setting for configs).
    """

    def __init__(
        self,
        dsae_checkpoint: str | None = None,
        feature_index: int = 0,
        keypoints: int | None = None,
        window_width: int = 32,
        window_height: int = 24,
        encoding: str = "coord",
        pe_levels: int = 1,
        lr: float = LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
        channels_last: bool = True,
        dsae: dict | None = None,
    ):
        super().__init__(window_width, window_height, encoding, pe_levels, lr, weight_decay,
                         align_weight, channels_last)  # fmt: skip
        self.save_hyperparameters()
        self.locator, self.hparams["dsae"] = frozen_dsae(dsae_checkpoint, dsae, keypoints)
        if not 0 <= feature_index < self.locator.keypoints:
            raise ValueError(
                f"feature_index {feature_index} is not a keypoint of the DSAE "
                f"(0..{self.locator.keypoints - 1})"
            )
        self.feature_index = feature_index

    def train(self, mode: bool = True) -> HeuristicCropPolicy:
        super().train(mode)
        self.locator.eval()  # frozen
        return self

    @torch.no_grad()
    def window_centres(self, images: np.ndarray, target_pixels: np.ndarray) -> np.ndarray:
        """Keypoint ``feature_index`` of each frame, in the frames' pixels (never the target)."""
        latent = dsae_latents(self.locator, images)
        pixels = keypoint_pixels(latent, *BASE_SIZE)[:, self.feature_index]
        scale = np.array([images.shape[2] / BASE_SIZE[0], images.shape[1] / BASE_SIZE[1]])
        return pixels.double().cpu().numpy() * scale
