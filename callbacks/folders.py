"""Where a run writes its files: its logger's folder, or nowhere."""

from __future__ import annotations

import lightning as L


def run_folder(trainer: L.Trainer) -> str | None:
    """The run's folder (``save_dir/name/version``), or ``None`` when the run logs nowhere
    (``--trainer.logger false``, ``fast_dev_run``): its configs, GIFs and pictures are then
    not written, rather than written into the working directory."""
    if trainer.logger is None or trainer.fast_dev_run:
        return None
    return trainer.log_dir  # a collective call under DDP: every rank asks
