"""``BasePolicy``: the LightningModule every controller builds on, and the policy protocol.

A policy is trained by behavioural cloning (MSE on the expert action, optionally plus the
alignment loss of thesis section 5.3.2) and controls the simulator through ``reset()`` and
``act(observation)``. Subclasses only build their network, declare their ``input_spec`` and
implement ``forward(batch)``; preprocessing is :mod:`lit_attention.preprocess`, shared with
the DataModules.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torchmetrics.regression import MeanSquaredError

from lit_attention import keys
from lit_attention.common.checkpoints import CheckpointError, init_kwargs, read_checkpoint
from lit_attention.policy import Gaze, current_name, import_class, qualified_name
from lit_attention.preprocess import DataRequest, InputSpec, observation_inputs, window_boxes

LEARNING_RATE = 1e-4  # Adam 1e-4 for full-image and hard-attention nets (original code)
POLICY_CLASS_KEY = "policy_class"
DISTANCE_BANDS = ("near", "far")  # frames inside / outside the expert's slow-down radius


def alignment_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean angle between predicted and expert velocity, and rotation, vectors (thesis eq. 5.5).

    Samples whose expert vector is zero (arrival frames) have no direction and are skipped.
    """
    losses = []
    for part in (slice(0, 3), slice(3, 6)):
        p, t = predicted[:, part], target[:, part]
        valid = t.norm(dim=1) > 1e-6
        if valid.any():
            cosine = F.cosine_similarity(p[valid], t[valid], dim=1, eps=1e-8)
            losses.append(torch.arccos(cosine.clamp(-1 + 1e-6, 1 - 1e-6)).mean())
    return torch.stack(losses).mean() if losses else predicted.sum() * 0.0


def family_mismatch(stored: str, wanted: str) -> str:
    """The one-line error for a checkpoint of another model family."""
    return (
        f"checkpoint holds a {stored.rsplit('.', 1)[-1]} model, not a "
        f"{wanted.rsplit('.', 1)[-1]}; load it with its own class or `lit-attention evaluate`"
    )


def stored_policy_class(checkpoint: dict[str, Any]) -> str | None:
    """The qualified name of the policy class a checkpoint holds (``None``: not a policy's),
    as the code names it today."""
    stored = checkpoint.get(POLICY_CLASS_KEY)
    return None if stored is None else current_name(stored)


def policy_from_checkpoint(
    checkpoint: dict[str, Any], expected: type[BasePolicy] | None = None
) -> BasePolicy:
    """The policy a checkpoint dictionary (:func:`read_checkpoint`) holds, on the CPU, in eval
    mode: built from its recorded class and hyperparameters, then given its weights."""
    stored = stored_policy_class(checkpoint)
    if stored is None:
        raise CheckpointError("the checkpoint is not a lit-attention policy checkpoint")
    if expected is not None and expected is not BasePolicy and stored != qualified_name(expected):
        raise ValueError(family_mismatch(stored, qualified_name(expected)))
    policy_class = import_class(stored)
    if not (isinstance(policy_class, type) and issubclass(policy_class, BasePolicy)):
        raise CheckpointError(f"the checkpoint names {stored}, which is not a policy class")
    policy = policy_class(**init_kwargs(checkpoint))
    policy.load_state_dict(checkpoint["state_dict"])
    return policy.eval()


class BasePolicy(L.LightningModule):
    """Shared training loop, optimiser and the :class:`~lit_attention.policy.Policy` interface.

    Args:
        lr: learning rate (Adam, or AdamW when ``weight_decay > 0``).
        weight_decay: AdamW decoupled weight decay (thesis section 5.3.3); 0 uses Adam.
        align_weight: weight of the alignment loss (thesis section 5.3.2); 0 disables it.
    """

    input_spec: InputSpec
    trains_faster_in_fp32: bool = False
    """Keep fp32 on a bf16-capable CPU (``lit_attention.common.precision``): for networks so small
    that autocast's casts cost more than bf16 saves."""

    def __init__(
        self, lr: float = LEARNING_RATE, weight_decay: float = 0.0, align_weight: float = 0.0
    ):
        super().__init__()
        if lr <= 0:
            raise ValueError(f"lr must be positive, got {lr}")
        if weight_decay < 0 or align_weight < 0:
            raise ValueError(
                f"weight_decay and align_weight must be >= 0, got {weight_decay}, {align_weight}"
            )
        self.lr = lr
        self.weight_decay = weight_decay
        self.align_weight = align_weight
        # Which part of the action the controller gets wrong: the squared error of each
        # component (vx, vy, vz, rx, ry, rz) over a whole split, reduced over DDP ranks.
        components = len(keys.ACTION_COMPONENTS)
        self.component_mse = torch.nn.ModuleDict(
            {stage: MeanSquaredError(num_outputs=components) for stage in ("val", "test")}
        )
        # Where it gets it wrong: inside or outside the expert's slow-down radius. Metrics,
        # not per-batch logs: a DDP rank may see no frame of a band in a batch or an epoch.
        self.band_mse = torch.nn.ModuleDict(
            {f"{stage}_{band}": MeanSquaredError() for stage in ("val", "test")
             for band in DISTANCE_BANDS}
        )  # fmt: skip
        BasePolicy.on_train_epoch_start(self)  # a subclass hook may need its own attributes

    # --- subclasses ---------------------------------------------------------------------
    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:  # pragma: no cover
        raise NotImplementedError

    # --- training -----------------------------------------------------------------------
    def on_fit_start(self) -> None:
        # Lightning keeps each module's mode at fit start, and a part loaded from a checkpoint
        # comes in eval mode (the MetaSTN's DSAE encoder, the retrained stage's MetaSTN): it
        # would train on frozen batch-norm statistics. A policy's frozen parts stay in eval
        # through its own train().
        self.train()

    def predictions(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted and expert actions ``(N, 6)`` of a batch's samples."""
        # Under bf16 mixed precision the network's output is bf16; the losses stay fp32.
        return self(batch).float(), batch[keys.ACTION]

    def compute_loss(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return self.losses(*self.predictions(batch))

    def losses(self, predicted: torch.Tensor, target: torch.Tensor) -> dict[str, torch.Tensor]:
        mse = F.mse_loss(predicted, target)
        if self.align_weight == 0:
            return {"loss": mse}  # logging fewer metrics keeps the training step lean
        align = alignment_loss(predicted, target)
        return {"loss": mse + self.align_weight * align, "mse": mse, "align": align}

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        losses = self.compute_loss(batch)
        # Sum the epoch's losses here and log once per epoch: per-step `self.log` calls cost
        # about 8% of a small model's CPU training step (bench/train.py).
        size = len(self.real_samples(batch, batch[keys.ACTION]))  # frames, as val/loss weighs
        for name, value in losses.items():
            self._train_sums[name] = self._train_sums.get(name, 0.0) + value.detach() * size
        self._train_count += size
        return losses["loss"]

    def on_train_epoch_start(self) -> None:
        self._train_sums: dict[str, torch.Tensor] = {}
        self._train_count = 0

    def on_train_epoch_end(self) -> None:
        for name, total in self._train_sums.items():
            self.log(f"train/{name}", total / self._train_count, prog_bar=name == "loss",
                     sync_dist=True)  # fmt: skip

    def real_samples(self, batch: dict[str, torch.Tensor], values: torch.Tensor) -> torch.Tensor:
        """The entries of a per-sample tensor that :meth:`predictions` keeps, in its order."""
        return values

    def _evaluation_step(self, batch: dict[str, torch.Tensor], stage: str) -> torch.Tensor:
        predicted, target = self.predictions(batch)
        losses = self.losses(predicted, target)
        size = len(target)
        for name, value in losses.items():
            self.log(f"{stage}/{name}", value, batch_size=size, prog_bar=name == "loss",
                     sync_dist=True)  # fmt: skip
        self.component_mse[stage].update(predicted, target)
        if keys.NEAR_TARGET in batch:
            near = self.real_samples(batch, batch[keys.NEAR_TARGET])
            for band, rows in zip(DISTANCE_BANDS, (near, ~near), strict=True):
                self.band_mse[f"{stage}_{band}"].update(predicted[rows], target[rows])
        return losses["loss"]

    def _log_epoch_errors(self, stage: str) -> None:
        metric = self.component_mse[stage]
        for name, value in zip(keys.ACTION_COMPONENTS, metric.compute(), strict=True):
            self.log(f"{stage}/mse_{name}", value)
        metric.reset()
        for band in DISTANCE_BANDS:  # STAGE/mse_near and STAGE/mse_far
            metric = self.band_mse[f"{stage}_{band}"]
            if metric.update_count:  # batches carry keys.NEAR_TARGET
                value = metric.compute()  # reduced over ranks: NaN if the band had no frame
                if torch.isfinite(value):
                    self.log(f"{stage}/mse_{band}", value)
            metric.reset()

    def on_validation_epoch_end(self) -> None:
        self._log_epoch_errors("val")

    def on_test_epoch_end(self) -> None:
        self._log_epoch_errors("test")

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        return self._evaluation_step(batch, "val")

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        return self._evaluation_step(batch, "test")

    def transfer_batch_to_device(self, batch: Any, device: torch.device, dataloader_idx: int):
        # Batches are flat dicts of tensors: move them directly instead of Lightning's generic
        # recursive collection walk, which costs more than a small model's step on the CPU.
        if isinstance(batch, dict):
            return {key: value.to(device, non_blocking=True) for key, value in batch.items()}
        return super().transfer_batch_to_device(batch, device, dataloader_idx)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        # The fused kernel updates every parameter in one pass: the same Adam, but the step
        # costs about 15% of a 32x24 crop net's training step when run tensor by tensor.
        if self.weight_decay > 0:
            return torch.optim.AdamW(
                self.parameters(), lr=self.lr, weight_decay=self.weight_decay, fused=True
            )
        return torch.optim.Adam(self.parameters(), lr=self.lr, fused=True)

    # --- policy -------------------------------------------------------------------------
    def reset(self) -> None:
        """Start of an episode; feed-forward policies keep no state."""

    def data_request(self) -> DataRequest:
        """What this policy needs from its DataModule: its input, and where its windows go."""
        return DataRequest(self.input_spec, self.window_centres)

    def window_centres(self, images: np.ndarray, target_pixels: np.ndarray) -> np.ndarray:
        """Where the policy looks: the centres ``(N, 2)`` of its crop windows in the pixels of
        ``images`` (uint8 ``(N, H, W, 3)``). Hard attention uses the privileged target pixel
        (as in the thesis); policies that find their own window override this. Training
        crops, ``act`` and the drawn box all come from it."""
        return np.asarray(target_pixels, dtype=np.float64).reshape(-1, 2)

    def window(self, observation: dict[str, Any]) -> np.ndarray | None:
        """The box ``(x0, y0, x1, y1)`` the policy reads in the observation's image pixels,
        or ``None`` when it reads the whole image (or no image)."""
        if self.input_spec.kind != "crop":
            return None
        height, width = np.asarray(observation[keys.IMAGE]).shape[:2]
        return window_boxes(self.observation_centre(observation), self.input_spec, (width, height))[
            0
        ]

    def gazes(self, observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
        """The window of each observation (none for a policy that reads the whole image)."""
        boxes = [self.window(obs) for obs in observations]
        return [None if box is None else Gaze(box=box) for box in boxes]

    def grounding_gazes(self, observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
        """Where the policy looked, for grounding (saliency where it has no gaze of its own)."""
        from lit_attention.models.saliency import grounding_gazes

        return grounding_gazes(self, observations)

    def observation_centre(self, observation: dict[str, Any]) -> np.ndarray:
        """:meth:`window_centres` of one observation: ``(1, 2)``."""
        image = np.asarray(observation[keys.IMAGE])[None]
        return self.window_centres(image, np.asarray(observation[keys.TARGET_PIXEL])[None])

    def _observation_batch(self, observation: dict[str, Any]) -> dict[str, torch.Tensor]:
        """One raw observation as a network batch of one (eval mode, on the policy's device)."""
        if self.training:
            self.eval()
        centre = self.observation_centre(observation) if self.input_spec.kind == "crop" else None
        inputs = observation_inputs(observation, self.input_spec, centre)
        return {k: torch.from_numpy(v).to(self.device) for k, v in inputs.items()}

    @torch.no_grad()
    def act(self, observation: dict[str, Any]) -> np.ndarray:
        """The action for one raw simulator observation (uint8 image, target pixel, pose)."""
        batch = self._observation_batch(observation)
        # Always fp32, even when called inside a bf16 autocast region (a callback during
        # training): batch-1 bf16 inference is no faster for the crop nets (docs/performance.md).
        with torch.autocast(self.device.type, enabled=False):
            return self(batch)[0].double().cpu().numpy()

    # --- checkpoints --------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[POLICY_CLASS_KEY] = qualified_name(type(self))

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        stored = stored_policy_class(checkpoint)
        if stored is not None and stored != qualified_name(type(self)):
            raise ValueError(family_mismatch(stored, qualified_name(type(self))))

    @classmethod
    def load_policy(cls, checkpoint_path: str | Path) -> BasePolicy:
        """Load a policy checkpoint safely (tensors and plain data only) onto the CPU. On
        ``BasePolicy`` itself this loads whatever family the checkpoint holds; on a subclass,
        a checkpoint of another family is refused."""
        return policy_from_checkpoint(read_checkpoint(checkpoint_path), cls)


RecurrentState = Any
"""Whatever a :class:`SequencePolicy` carries from one step to the next (``None``: start)."""


class SequencePolicy(BasePolicy):
    """A recurrent controller: trained on padded whole demonstrations
    (:class:`datamodules.sequences.SequenceDataModule`, with its ``mask``), it runs one step at
    a time in closed loop, its state carried from ``act`` to ``act`` and cleared by ``reset``
    at the start of every episode. Subclasses implement :meth:`run`.
    """

    _state: RecurrentState = None  # the episode so far; reset() clears it

    def run(
        self, inputs: torch.Tensor, state: RecurrentState, mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, RecurrentState]:
        """Actions ``(B, T, 6)`` for network inputs ``(B, T, ...)`` from ``state``; ``mask (B,
        T)`` marks a padded batch's real steps (``None``: all are real)."""
        raise NotImplementedError  # pragma: no cover

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.run(batch[keys.INPUT], None, batch.get(keys.MASK))[0]

    def predictions(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The real (unpadded) steps only: masked MSE over the sequences."""
        if keys.MASK not in batch:
            raise ValueError(
                f"{type(self).__name__} trains on whole demonstrations: use "
                "data.class_path: datamodules.sequences.SequenceDataModule"
            )
        predicted = self(batch).float()
        return self.real_samples(batch, predicted), self.real_samples(batch, batch[keys.ACTION])

    def real_samples(self, batch: dict[str, torch.Tensor], values: torch.Tensor) -> torch.Tensor:
        return values[batch[keys.MASK]]

    def reset(self) -> None:
        self._state = None

    def grounding_gazes(self, observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
        return self.gazes(observations)  # no saliency: it would need the state at each step

    @torch.no_grad()
    def act(self, observation: dict[str, Any]) -> np.ndarray:
        """One step of the episode: the action, and the state advanced by this frame."""
        frame = self._observation_batch(observation)[keys.INPUT][:, None]  # (1, 1, ...)
        with torch.autocast(self.device.type, enabled=False):  # fp32, as BasePolicy.act
            actions, self._state = self.run(frame, self._state)
        return actions[0, 0].double().cpu().numpy()
