"""``DeepSpatialAutoencoder``: keypoints learnt from demonstrations (thesis chapter 6).

The encoder's spatial soft-argmax gives ``k`` keypoints per frame; three weighted losses
shape them (original code sections 3-4): reconstruction of a 32x24 grayscale image from the
keypoints alone, g_slow (keypoints should move smoothly: the squared acceleration over
frames t-1, t, t+1 of a demonstration, boundary frames duplicated) and the expert action from
a small head. Each term is summed over its elements and divided by the batch size, as in the
original. The thesis's final weights are (0, 1, 1).

Batches must hold consecutive frames in demonstration order with the batch positions of
each frame's neighbours (``DemonstrationDataModule(batch_by_demo=True)``, whole
demonstrations or runs of ``run_length`` frames), so every frame is encoded once per step.
It is not a policy: it trains through ``lit-attention fit --config configs/dsae.yaml`` and its
encoder is then used by keypoint-based controllers.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torchmetrics import Metric

from lit_attention import keys
from lit_attention.common.checkpoints import SUMMARY_KEY
from lit_attention.nn.dsae import (
    DSAE_KEYPOINTS,
    RECONSTRUCTION_SIZE,
    SOFTMAX_TEMPERATURE,
    ActionHead,
    DSAEDecoder,
    DSAEEncoder,
    keypoint_pixels,
)
from lit_attention.nn.frozen import DSAE_INPUT
from lit_attention.preprocess import DataRequest

DSAE_LEARNING_RATE = 1e-3  # Adam 1e-3 (original code section 4)
THESIS_WEIGHTS = (0.0, 1.0, 1.0)  # reconstruction, g_slow, action: the final runs'
_GRAY = (0.299, 0.587, 0.114)  # ITU-R BT.601 luma


def grayscale_target(images: torch.Tensor, size: tuple[int, int] = RECONSTRUCTION_SIZE):
    """The reconstruction target: ``(B, 3, H, W)`` images in [-1, 1] as area-averaged
    ``(B, 1, h, w)`` grayscale in [-1, 1]."""
    weights = torch.tensor(_GRAY, dtype=images.dtype, device=images.device).view(1, 3, 1, 1)
    gray = (images * weights).sum(dim=1, keepdim=True)
    return F.adaptive_avg_pool2d(gray, (size[1], size[0]))


def slowness(latent: torch.Tensor, previous: torch.Tensor, following: torch.Tensor):
    """Per-frame g_slow ``||f(t+1) - 2 f(t) + f(t-1)||^2`` ``(B,)``, with ``previous`` and
    ``following`` the batch positions of each frame's neighbours (the frame itself at a
    demonstration's start or end: the original's duplicated boundary frames). A frame whose
    neighbour is not in the batch (-1) is context: its value is meaningless, and callers
    leave it out (:func:`own_frames`)."""
    index = torch.arange(len(latent), device=latent.device)
    before = latent[torch.where(previous >= 0, previous, index)]
    after = latent[torch.where(following >= 0, following, index)]
    return (after - 2 * latent + before).pow(2).sum(dim=1)


def own_frames(batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Frames whose neighbours are both in the batch ``(B,)``: they carry the loss; the
    others are a run's context, there for their neighbours' g_slow."""
    return (batch[keys.PREVIOUS_FRAME] >= 0) & (batch[keys.NEXT_FRAME] >= 0)


class KeypointDistance(Metric):
    """Mean pixel distance of every keypoint to the target pixel over a split; ``compute``
    gives the per-keypoint means (thesis table 6.1 reports the smallest). ``spreads`` gives
    how far each keypoint and the target wander over the split (the root of the summed x and
    y variances): keypoints that hardly move while the target does cannot be tracking it."""

    full_state_update = False

    def __init__(self, keypoints: int):
        super().__init__()
        for name, shape in (
            ("total", (keypoints,)),
            ("count", ()),
            ("moments", (2, keypoints + 1, 2)),
        ):
            self.add_state(
                name, default=torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum"
            )

    def update(self, pixels: torch.Tensor, target: torch.Tensor) -> None:
        finite = torch.isfinite(target).all(dim=1)  # the target may be behind the camera
        pixels, target = pixels[finite].double(), target[finite].double()
        self.total += (pixels - target[:, None, :]).norm(dim=-1).sum(dim=0)  # (k,)
        self.count += len(target)
        points = torch.cat([pixels, target[:, None, :]], dim=1)  # (B, k + 1, 2)
        self.moments += torch.stack([points.sum(dim=0), points.pow(2).sum(dim=0)])

    def compute(self) -> torch.Tensor:
        return self.total / self.count.clamp(min=1)

    def spreads(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-keypoint spread ``(k,)`` and the target's, in pixels."""
        mean, square = self.moments / self.count.clamp(min=1)
        spread = (square - mean.pow(2)).clamp(min=0).sum(dim=-1).sqrt()
        return spread[:-1], spread[-1]


class DeepSpatialAutoencoder(L.LightningModule):
    """Deep spatial autoencoder on the full 128x96 image.

    Args:
        keypoints: number of keypoints k (64 in the thesis: 128 numbers).
        reconstruction_weight: weight of the grayscale reconstruction loss.
        slow_weight: weight of g_slow.
        action_weight: weight of the action loss.
        lr: Adam learning rate (original code: 1e-3).
        channels_last: keep the encoder in channels-last memory format (faster on the CPU).
        temperature: initial soft-argmax temperature, learnt from there (original code: 1).
            A lower start sharpens the softmax from the first step (docs/spatial_features.md).
    """

    def __init__(
        self,
        keypoints: int = DSAE_KEYPOINTS,
        reconstruction_weight: float = THESIS_WEIGHTS[0],
        slow_weight: float = THESIS_WEIGHTS[1],
        action_weight: float = THESIS_WEIGHTS[2],
        lr: float = DSAE_LEARNING_RATE,
        channels_last: bool = True,
        temperature: float = SOFTMAX_TEMPERATURE,
    ):
        super().__init__()
        weights = (reconstruction_weight, slow_weight, action_weight)
        if min(weights) < 0 or max(weights) == 0:
            raise ValueError(f"loss weights must be >= 0 and not all zero, got {weights}")
        if lr <= 0:
            raise ValueError(f"lr must be positive, got {lr}")
        self.save_hyperparameters()
        self.weights = dict(zip(("reconstruction", "slow", "action"), weights, strict=True))
        self.lr = lr
        self.input_spec = DSAE_INPUT
        self.encoder = DSAEEncoder(keypoints, channels_last=channels_last, temperature=temperature)
        self.decoder = DSAEDecoder(self.encoder.latent_dim)
        self.head = ActionHead(self.encoder.latent_dim, hidden_layers=1)
        self.keypoint_distance = KeypointDistance(keypoints)
        self.keypoint_distances: torch.Tensor | None = None  # per keypoint, last validation

    def data_request(self) -> DataRequest:
        """The whole 128x96 frame (with its target pixel, for the keypoint distance)."""
        return DataRequest(self.input_spec)

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The keypoints ``(B, 2k)`` in [-1, 1] (x0, y0, x1, y1, ...)."""
        return self.encoder(batch[keys.INPUT])

    def losses(
        self, batch: dict[str, torch.Tensor]
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """The loss terms over the batch's own frames, summed and divided by their number,
        and the keypoints of every frame."""
        images = batch[keys.INPUT]
        latent = self(batch)  # fp32: the soft-argmax runs outside autocast
        own = own_frames(batch)
        reconstruction = self.decoder(latent[own]).float() - grayscale_target(images[own])
        terms = {
            "reconstruction": reconstruction.pow(2).sum(),
            "slow": slowness(latent, batch[keys.PREVIOUS_FRAME], batch[keys.NEXT_FRAME])[own].sum(),
            "action": (self.head(latent[own]).float() - batch[keys.ACTION][own]).pow(2).sum(),
        }
        size = own.sum().clamp(min=1)
        losses = {name: value / size for name, value in terms.items()}
        losses["loss"] = sum(self.weights[name] * losses[name] for name in terms)
        return losses, latent

    def _log(self, stage: str, losses: dict[str, torch.Tensor], size: int) -> None:
        for name, value in losses.items():
            self.log(f"{stage}/{name}", value, batch_size=size, on_step=False, on_epoch=True,
                     prog_bar=name == "loss", sync_dist=True)  # fmt: skip

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        losses, _ = self.losses(batch)
        self._log("train", losses, int(own_frames(batch).sum()))
        return losses["loss"]

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        losses, latent = self.losses(batch)
        own = own_frames(batch)
        self._log("val", losses, int(own.sum()))
        pixels = keypoint_pixels(latent[own], self.input_spec.width, self.input_spec.height)
        self.keypoint_distance.update(pixels, batch[keys.TARGET_PIXEL][own])
        return losses["loss"]

    def on_validation_epoch_end(self) -> None:
        distances = self.keypoint_distance.compute()
        spreads, target_spread = self.keypoint_distance.spreads()
        self.log("val/keypoint_min_distance_px", distances.min().float())
        self.log("val/keypoint_best_index", distances.argmin().float())
        self.log("val/keypoint_spread_px", spreads.mean().float())  # a still keypoint: 0
        self.log("val/target_spread_px", target_spread.float())
        self.log("val/temperature", self.encoder.softargmax.temperature.detach().float())
        self.keypoint_distances = distances.detach()  # ranks the keypoints (KeypointTracks)
        self.keypoint_distance.reset()

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        if self.keypoint_distances is not None:  # the figure `fit` prints for its best
            distance = float(self.keypoint_distances.min())
            checkpoint[SUMMARY_KEY] = {"val/keypoint_min_distance_px": distance}

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.parameters(), lr=self.lr, fused=True)

    def keypoints_px(self, images: torch.Tensor) -> torch.Tensor:
        """Keypoints of network-input images as ``(B, k, 2)`` pixels of the 128x96 image."""
        latent = self.encoder(images)
        return keypoint_pixels(latent, self.input_spec.width, self.input_spec.height)
