"""``QuietProgressBar`` and ``ParameterCount``: a fit's console shows what the project says,
not library internals.

Lightning's bar shows the logger's version (``v_num``), which for a grid cell is the tail of
``seed0.partial`` (``tial``); its model summary table adds a FLOPs column of zeros and a
warning that it cannot size bf16 weights. The bar here drops ``v_num``; one line replaces the
table; Lightning's warnings about the project's own choices and its library lines are
silenced for the project's runs (:func:`quiet_known_warnings`).
"""

from __future__ import annotations

import logging
import warnings
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import TQDMProgressBar
from lightning.pytorch.utilities import rank_zero_info


class QuietProgressBar(TQDMProgressBar):
    """Lightning's bar without the logger's version number."""

    def get_metrics(self, trainer: L.Trainer, pl_module: L.LightningModule) -> dict[str, Any]:
        metrics = super().get_metrics(trainer, pl_module)
        metrics.pop("v_num", None)
        return metrics


class ParameterCount(L.Callback):
    """One line at the start of a fit: the model's trainable and frozen parameters."""

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        trainable = sum(p.numel() for p in pl_module.parameters() if p.requires_grad)
        frozen = sum(p.numel() for p in pl_module.parameters() if not p.requires_grad)
        rank_zero_info(f"{type(pl_module).__name__}: {trainable:,} trainable parameters"
                       + (f", {frozen:,} frozen" if frozen else ""))  # fmt: skip


KNOWN_WARNINGS = (
    # the policies move their flat dict batches themselves (BasePolicy.transfer_batch_to_device)
    r"You have overridden `transfer_batch_to_device` in `LightningModule`",
    # frozen parts (a DSAE encoder, an RL agent) stay in eval mode by design
    r"Found \d+ module\(s\) in eval mode at the start of training",
    # the models log epoch means themselves; a small dataset has fewer batches than 50
    r"The number of training batches \(\d+\) is smaller than the logging interval",
    # Lightning's own call into torch's pytree, deprecated by this torch
    r"`isinstance\(treespec, LeafSpec\)` is deprecated",
    # the project's commands (reproduce, sweep, dagger, main([...])) pass their own arguments
    r"LightningCLI's args parameter is intended to run from within Python",
    # Lightning's own calls into jsonargparse, deprecated by this jsonargparse
    r"\s*(``instantiate_classes``|skip_none parameter) was deprecated in v4",
)
"""Lightning's warnings about this project's own choices, silenced for its runs only."""


LIBRARY_LINES = (
    "💡 Tip:",  # advertising another package
    "GPU available:", "TPU available:", "HPU available:",  # said when an accelerator is used
    "Using bfloat16 Automatic Mixed Precision",  # the project's own precision line says it
)  # fmt: skip


class _DropTips(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(LIBRARY_LINES)


def quiet_known_warnings() -> None:
    """Silence :data:`KNOWN_WARNINGS` (as Lightning issues them) and Lightning's tips."""
    for message in KNOWN_WARNINGS:
        warnings.filterwarnings("ignore", message=message, module=r"lightning\.")
    logger = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    if not any(isinstance(f, _DropTips) for f in logger.filters):
        logger.addFilter(_DropTips())
