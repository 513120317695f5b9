"""``KeypointPolicy``: a controller on the keypoints of a frozen deep spatial autoencoder
(thesis chapter 6; original code sections 3-4: MLP 128 -> 64 -> 64 -> 6, Adam 1e-3).

Training reads the keypoints the DataModule computed once for every cached frame with the
frozen encoder (``frozen_features``; cached on disk under a key of the DSAE checkpoint's
contents). In rollouts the policy runs the encoder and the MLP on the raw frame: it reads no
privileged input.
"""

from __future__ import annotations

from pathlib import Path

import torch

from lit_attention import keys
from lit_attention.checkpoints import CheckpointError, file_digest, read_checkpoint
from lit_attention.models.base import BasePolicy
from lit_attention.nn.spatial import ActionHead, DSAEEncoder
from lit_attention.preprocess import BASE_SIZE, InputSpec

KEYPOINT_LEARNING_RATE = 1e-3  # keypoint controller: Adam 1e-3 (original code section 4)
_ENCODER_PREFIX = "encoder."


def load_dsae_encoder(checkpoint_path: str | Path, keypoints: int | None = None) -> DSAEEncoder:
    """The encoder of a ``DeepSpatialAutoencoder`` checkpoint, frozen, in eval mode."""
    checkpoint = read_checkpoint(checkpoint_path)
    hparams = checkpoint.get("hyper_parameters", {})
    stored = hparams.get("keypoints")
    state = {
        k[len(_ENCODER_PREFIX) :]: v
        for k, v in checkpoint.get("state_dict", {}).items()
        if k.startswith(_ENCODER_PREFIX)
    }
    if stored is None or not state:
        raise CheckpointError(f"{checkpoint_path} is not a DeepSpatialAutoencoder checkpoint")
    if keypoints is not None and keypoints != stored:
        raise ValueError(
            f"the DSAE checkpoint {checkpoint_path} has {stored} keypoints, the config says "
            f"{keypoints}; pass keypoints: {stored} or another checkpoint"
        )
    encoder = DSAEEncoder(stored, channels_last=hparams.get("channels_last", True))
    encoder.load_state_dict(state)
    encoder.requires_grad_(False)
    return encoder.eval()


class KeypointPolicy(BasePolicy):
    """MLP ``2k -> 64 -> 64 -> 6`` on the keypoints of a frozen DSAE.

    Args:
        dsae_checkpoint: checkpoint of a trained ``DeepSpatialAutoencoder``.
        keypoints: the DSAE's number of keypoints (``None``: whatever the checkpoint has; a
            different number is refused).
        lr: Adam learning rate (original code: 1e-3).
        weight_decay: AdamW weight decay. align_weight: alignment loss.
    """

    def __init__(
        self,
        dsae_checkpoint: str,
        keypoints: int | None = None,
        lr: float = KEYPOINT_LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
    ):
        super().__init__(lr, weight_decay, align_weight)
        self.save_hyperparameters()
        self.encoder = load_dsae_encoder(dsae_checkpoint, keypoints)
        self.head = ActionHead(self.encoder.latent_dim, hidden_layers=2)
        self.input_spec = InputSpec("full", *BASE_SIZE)
        # The DataModule's feature cache is valid for this DSAE's weights only.
        self.feature_key = f"dsae-{file_digest(dsae_checkpoint)[:16]}"

    def train(self, mode: bool = True) -> KeypointPolicy:
        super().train(mode)
        self.encoder.eval()  # frozen: its BatchNorm keeps the DSAE's statistics
        return self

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
