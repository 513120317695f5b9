"""``BasePolicy``: the LightningModule every controller builds on, and the policy protocol.

A policy is trained by behavioural cloning (MSE on the expert action, optionally plus the
alignment loss of thesis section 5.3.2) and controls the simulator through ``reset()`` and
``act(observation)``. Subclasses only build their network, declare their ``input_spec`` and
implement ``forward(batch)``; preprocessing is :mod:`lit_attention.preprocess`, shared with
the DataModules.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F

from lit_attention import keys
from lit_attention.preprocess import InputSpec, observation_inputs

LEARNING_RATE = 1e-4  # Adam 1e-4 for full-image and hard-attention nets (original code)
POLICY_CLASS_KEY = "policy_class"


@runtime_checkable
class Policy(Protocol):
    """What rollouts need of a controller."""

    def reset(self) -> None: ...

    def act(self, observation: dict[str, Any]) -> np.ndarray: ...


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


def qualified_name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def family_mismatch(stored: str, wanted: str) -> str:
    """The one-line error for a checkpoint of another model family."""
    return (
        f"checkpoint holds a {stored.rsplit('.', 1)[-1]} model, not a "
        f"{wanted.rsplit('.', 1)[-1]}; load it with its own class or `lit-attention evaluate`"
    )


def stored_policy_class(checkpoint_path: str | Path) -> str | None:
    """The policy class recorded in a checkpoint file (``None`` if it records none)."""
    checkpoint = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
    return checkpoint.get(POLICY_CLASS_KEY)


class BasePolicy(L.LightningModule):
    """Shared training loop, optimiser and policy interface.

    Args:
        lr: learning rate (Adam, or AdamW when ``weight_decay > 0``).
        weight_decay: AdamW decoupled weight decay (thesis section 5.3.3); 0 uses Adam.
        align_weight: weight of the alignment loss (thesis section 5.3.2); 0 disables it.
    """

    input_spec: InputSpec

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

    # --- subclasses ---------------------------------------------------------------------
    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:  # pragma: no cover
        raise NotImplementedError

    # --- training -----------------------------------------------------------------------
    def compute_loss(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        predicted = self(batch)
        target = batch[keys.ACTION]
        mse = F.mse_loss(predicted, target)
        out = {"mse": mse, "loss": mse}
        if self.align_weight > 0:
            align = alignment_loss(predicted, target)
            out["align"] = align
            out["loss"] = mse + self.align_weight * align
        return out

    def _step(self, batch: dict[str, torch.Tensor], stage: str) -> torch.Tensor:
        losses = self.compute_loss(batch)
        batch_size = len(batch[keys.ACTION])
        on_step = stage == "train"
        for name, value in losses.items():
            tag = f"{stage}/{name}"
            self.log(tag, value, batch_size=batch_size, on_step=on_step, on_epoch=True,
                     prog_bar=name == "loss", sync_dist=not on_step)  # fmt: skip
        return losses["loss"]

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        return self._step(batch, "val")

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        return self._step(batch, "test")

    def configure_optimizers(self) -> torch.optim.Optimizer:
        if self.weight_decay > 0:
            return torch.optim.AdamW(self.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        return torch.optim.Adam(self.parameters(), lr=self.lr)

    # --- policy -------------------------------------------------------------------------
    def reset(self) -> None:
        """Start of an episode; feed-forward policies keep no state."""

    @torch.no_grad()
    def act(self, observation: dict[str, Any]) -> np.ndarray:
        """The action for one raw simulator observation (uint8 image, target pixel, pose)."""
        if self.training:
            self.eval()
        inputs = observation_inputs(observation, self.input_spec)
        batch = {k: torch.from_numpy(v).to(self.device) for k, v in inputs.items()}
        return self(batch)[0].double().cpu().numpy()

    # --- checkpoints --------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[POLICY_CLASS_KEY] = qualified_name(type(self))

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        stored = checkpoint.get(POLICY_CLASS_KEY)
        if stored is not None and stored != qualified_name(type(self)):
            raise ValueError(family_mismatch(stored, qualified_name(type(self))))

    @classmethod
    def load_policy(cls, checkpoint_path: str | Path, map_location: Any = "cpu") -> BasePolicy:
        """Load a policy checkpoint. On ``BasePolicy`` itself this loads whatever family the
        checkpoint holds; on a subclass, a checkpoint of another family is refused."""
        stored = stored_policy_class(checkpoint_path)
        if stored is None:
            raise ValueError(f"{checkpoint_path} is not a lit-attention policy checkpoint")
        if cls is not BasePolicy and stored != qualified_name(cls):
            raise ValueError(family_mismatch(stored, qualified_name(cls)))
        module_name, _, class_name = stored.rpartition(".")
        policy_class = getattr(importlib.import_module(module_name), class_name)
        return policy_class.load_from_checkpoint(checkpoint_path, map_location=map_location)
