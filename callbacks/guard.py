"""``NonFiniteGuard``: stop a fit at the first non-finite loss or weight, saying where.

Without it a NaN loss trains on silently, the rollout callback fails on NaN actions and the
run ends without a result. With it the fit stops with :class:`NonFiniteError` before the
epoch's validation, so no checkpoint of the broken weights is written: the last good one and
its result stay (the CLI evaluates the best checkpoint so far and exits non-zero).
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch


class NonFiniteError(RuntimeError):
    """The training loss or a weight became NaN or infinite."""


class NonFiniteGuard(L.Callback):
    """Checks the loss after every training step and the weights before every validation."""

    def on_train_batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
        batch_idx: int,
    ) -> None:  # fmt: skip
        loss = outputs.get("loss") if isinstance(outputs, dict) else outputs
        if isinstance(loss, torch.Tensor) and not torch.isfinite(loss.detach()).all():
            value = loss.detach().float().reshape(-1)[0].item()
            raise NonFiniteError(
                f"the training loss became {'nan' if math.isnan(value) else value} at epoch "
                f"{trainer.current_epoch} (step {trainer.global_step}); training stopped"
            )

    def on_validation_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        for name, parameter in pl_module.named_parameters():
            if not torch.isfinite(parameter.detach()).all():
                raise NonFiniteError(
                    f"weight {name} became non-finite in epoch {trainer.current_epoch}; "
                    "training stopped"
                )
