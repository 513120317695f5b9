"""Controllers on a frozen deep spatial autoencoder (thesis chapter 6).

``KeypointPolicy``: an MLP on the DSAE's keypoints (original code sections 3-4: MLP
128 -> 64 -> 64 -> 6, Adam 1e-3). The crop that follows a keypoint is
``models/heuristic_crop.py``.

Training reads the keypoints the DataModule computed once for every cached frame with the
frozen encoder (``frozen_features``; cached on disk under a key of the DSAE checkpoint's
contents). In rollouts the policy runs the encoder and the MLP on the raw frame: it reads no
privileged input.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from lit_attention import keys
from lit_attention.models.base import BasePolicy
from lit_attention.nn.dsae import ActionHead, keypoint_pixels
from lit_attention.nn.frozen import DSAE_INPUT, frozen_dsae, weights_key
from lit_attention.policy import Gaze, acted_gazes
from lit_attention.preprocess import BASE_SIZE, DataRequest

KEYPOINT_LEARNING_RATE = 1e-3  # keypoint controller: Adam 1e-3 (original code section 4)


class KeypointPolicy(BasePolicy):
    """MLP ``2k -> 64 -> 64 -> 6`` on the keypoints of a frozen DSAE.

    Args:
        dsae_checkpoint: checkpoint of a trained ``DeepSpatialAutoencoder``.
        keypoints: the DSAE's number of keypoints (``None``: whatever the checkpoint has; a
            different number is refused).
        lr: Adam learning rate (original code: 1e-3).
        weight_decay: AdamW weight decay. align_weight: alignment loss.
        dsae: the DSAE's architecture, recorded from ``dsae_checkpoint`` when the policy is
            built; a policy checkpoint carries it with the encoder's weights and is rebuilt
            from it without the DSAE's file (not a setting for configs).
    """

    def __init__(
        self,
        dsae_checkpoint: str | None = None,
        keypoints: int | None = None,
        lr: float = KEYPOINT_LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
        dsae: dict | None = None,
    ):
        super().__init__(lr, weight_decay, align_weight)
        self.save_hyperparameters()
        self.encoder, self.hparams["dsae"] = frozen_dsae(dsae_checkpoint, dsae, keypoints)
        self.head = ActionHead(self.encoder.latent_dim, hidden_layers=2)
        self.input_spec = DSAE_INPUT
        self._features: torch.Tensor | None = None  # the latest act()'s keypoints (1, 2k)
        self.keypoint_history: list[np.ndarray] = []  # (k, 2) image pixels of every act()

    @property
    def feature_key(self) -> str:
        """The DataModule's feature cache is valid for this DSAE's weights only."""
        return f"dsae-{weights_key(self.encoder)}"

    def train(self, mode: bool = True) -> KeypointPolicy:
        super().train(mode)
        self.encoder.eval()  # frozen: its BatchNorm keeps the DSAE's statistics
        return self

    def data_request(self) -> DataRequest:
        """Frames as the DSAE reads them, replaced by its keypoints once per frame."""
        return DataRequest(self.input_spec, None, self.frozen_features, self.feature_key)

    @torch.no_grad()
    def frozen_features(self, images: torch.Tensor) -> torch.Tensor:
        """Keypoints ``(B, 2k)`` of network-input images ``(B, 3, 96, 128)``."""
        return self.encoder(images).float()

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        x = batch[keys.INPUT]
        if x.dim() == 4:  # raw frames (act, rollouts): encode them first
            x = self._features = self.frozen_features(x)
        return self.head(x)

    def reset(self) -> None:
        super().reset()
        self.keypoint_history = []

    def act(self, observation: dict[str, Any]) -> np.ndarray:
        """One step; its keypoints are kept, in the observation's pixels, for the gazes."""
        action = super().act(observation)
        height, width = np.asarray(observation[keys.IMAGE]).shape[:2]
        points = keypoint_pixels(self._features, *BASE_SIZE)[0].cpu().numpy()
        self.keypoint_history.append(points * [width / BASE_SIZE[0], height / BASE_SIZE[1]])
        return action

    def gazes(self, observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
        """The keypoints of every ``act`` of the episode, in order (none after the last)."""
        return acted_gazes([Gaze(keypoints=k) for k in self.keypoint_history], observations)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        parameters = list(self.head.parameters())
        if self.weight_decay > 0:
            return torch.optim.AdamW(parameters, lr=self.lr, weight_decay=self.weight_decay)
        return torch.optim.Adam(parameters, lr=self.lr)


# Checkpoints and run configs written before the move name this module's path for it
# (Lightning's ckpt_path reads its ``_class_path``): it still imports from here.
from lit_attention.models.heuristic_crop import HeuristicCropPolicy  # noqa: E402, F401
