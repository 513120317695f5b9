"""``FitClock``: how long a fit has trained, in wall-clock seconds, kept in every checkpoint.

A resumed fit counts on from its checkpoint's time, so the figure covers the training up to
that checkpoint whatever interruptions it had. The evaluation writes the evaluated (best)
checkpoint's into ``result.json`` (``training_seconds``), for the report's table 9.6.
"""

from __future__ import annotations

import time
from typing import Any

import lightning as L

STATE_KEY = "seconds"


class FitClock(L.Callback):
    """Adds up the wall-clock time between the start of a fit and each checkpoint."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._mark: float | None = None

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._mark = time.perf_counter()

    def total(self) -> float:
        """The seconds trained so far, this process's and any resumed-from checkpoint's."""
        running = 0.0 if self._mark is None else time.perf_counter() - self._mark
        return self.seconds + running

    def state_dict(self) -> dict[str, Any]:
        return {STATE_KEY: self.total()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.seconds = float(state_dict.get(STATE_KEY, 0.0))
        self._mark = time.perf_counter()  # the time before the restore belongs to no fit
