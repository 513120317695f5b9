"""Controllers on a frozen deep spatial autoencoder (thesis chapter 6).

``KeypointPolicy``: an MLP on the DSAE's keypoints (original code sections 3-4: MLP
128 -> 64 -> 64 -> 6, Adam 1e-3). ``HeuristicCropPolicy``: hard attention whose window
follows one of the DSAE's keypoints.

Training reads the keypoints the DataModule computed once for every cached frame with the
frozen encoder (``frozen_features``; cached on disk under a key of the DSAE checkpoint's
contents). In rollouts the policy runs the encoder and the MLP on the raw frame: it reads no
privileged input.
"""

from __future__ import annotations

import numpy as np
import torch

from lit_attention import keys
from lit_attention.models.base import LEARNING_RATE, BasePolicy
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.nn.dsae import ActionHead, keypoint_pixels
from lit_attention.nn.frozen import DSAE_INPUT, dsae_latents, frozen_dsae, weights_key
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
            x = self.frozen_features(x)
        return self.head(x)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        parameters = list(self.head.parameters())
        if self.weight_decay > 0:
            return torch.optim.AdamW(parameters, lr=self.lr, weight_decay=self.weight_decay)
        return torch.optim.Adam(parameters, lr=self.lr)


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
