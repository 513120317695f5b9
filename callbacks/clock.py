"""``FitClock``: how long a fit has trained, in wall-clock seconds, kept in every checkpoint.

A resumed fit counts on from its checkpoint's time, so the figure covers the training up to
that checkpoint whatever interruptions it had. The evaluation writes the evaluated (best)
checkpoint's into ``result.json`` (``training_seconds``), for the report's table 9.6.

It also keeps what the fit computed on and in which precision (``device``, ``precision``):
the same seed and command need not give the same weights on another CPU or in another
precision, so a record says where it came from. A fit resumed elsewhere names both.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import lightning as L

from lit_attention import keys
from lit_attention.common.precision import compute_device

STATE_KEY = "seconds"
DEVICE_KEY = "device"
PRECISION_KEY = "precision"


class FitClock(L.Callback):
    """Adds up the wall-clock time between the start of a fit and each checkpoint."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._mark: float | None = None
        self.device: str | None = None  # as restored from a checkpoint, else this fit's
        self.precision: str | None = None

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._mark = time.perf_counter()
        self.device = _joined(self.device, compute_device(trainer.accelerator))
        self.precision = _joined(self.precision, str(trainer.precision))

    def total(self) -> float:
        """The seconds trained so far, this process's and any resumed-from checkpoint's."""
        running = 0.0 if self._mark is None else time.perf_counter() - self._mark
        return self.seconds + running

    def state_dict(self) -> dict[str, Any]:
        return {STATE_KEY: self.total(), DEVICE_KEY: self.device, PRECISION_KEY: self.precision}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.seconds = float(state_dict.get(STATE_KEY, 0.0))
        self.device = state_dict.get(DEVICE_KEY)
        self.precision = state_dict.get(PRECISION_KEY)
        self._mark = time.perf_counter()  # the time before the restore belongs to no fit


def _joined(before: str | None, now: str) -> str:
    """``now``, after what a resumed-from checkpoint recorded where that was another."""
    return now if before in (None, now) else f"{before}, then {now}"


class EpochClock(L.Callback):
    """Wall time and samples of each training epoch: the loop, its validation and whatever
    runs at the epoch's end (the rollouts), without the fit's set-up."""

    def __init__(self) -> None:
        self.seconds: list[float] = []
        self.samples: list[int] = []

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._start, self._samples = time.perf_counter(), 0

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self._samples += _samples(batch)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.seconds.append(time.perf_counter() - self._start)  # after validation in 2.x
        self.samples.append(self._samples)

    def rates(self) -> list[float]:
        """Samples per second of each epoch."""
        return [n / s for n, s in zip(self.samples, self.seconds, strict=True)]


def _samples(batch: dict | Sequence) -> int:
    """Demonstration steps in a batch; a (train, meta) pair of MetaSTN's counts its first."""
    return len(batch[keys.ACTION]) if isinstance(batch, dict) else _samples(batch[0])
