"""Tiny test configs: an override after a model config that points it at a tiny dataset."""

from __future__ import annotations

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def tiny_override(dataset: Path, tmp_path: Path, every_n_epochs: int = 1, **checkpoint) -> Path:
    """An override config (after the model's) pointing at the tiny dataset, with two cheap
    validation rollouts, logs in tmp and ``checkpoint`` changes to the ModelCheckpoint."""
    base = yaml.safe_load((ROOT / "configs/base.yaml").read_text())
    callbacks = base["trainer"]["callbacks"]
    for callback in callbacks:
        if callback["class_path"].endswith("RolloutEvaluation"):
            callback["init_args"].update(episodes=2, workers=1, every_n_epochs=every_n_epochs)
        if (
            callback["class_path"].endswith("ModelCheckpoint")
            and "monitor" in callback["init_args"]
        ):
            callback["init_args"].update(checkpoint)
    override = {
        "data": {"init_args": {"root": str(dataset), "demos": None, "test_trajectories": None}},
        "trainer": {
            "logger": {"init_args": {"save_dir": str(tmp_path / "runs")}},
            "enable_progress_bar": False,
            "default_root_dir": str(tmp_path),  # where fast_dev_run's checkpoints go
            "callbacks": callbacks,
        },
    }
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(override))
    return path


def tiny_config(source: Path, dataset: Path, tmp_path: Path, every_n_epochs: int = 1, **ckpt):
    """``--config`` arguments: a model config, then the tiny override."""
    override = tiny_override(dataset, tmp_path, every_n_epochs, **ckpt)
    return ["--config", str(source), "--config", str(override)]


def logged_events(run: Path):
    """The TensorBoard events a run directory (or one event file) holds, loaded."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run))
    events.Reload()
    return events


def generate_error(args: list[str], out: Path) -> str:
    """The one ``error:`` line of a ``generate`` refused in a subprocess (which must exit
    non-zero and leave ``out`` unwritten)."""
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "lit_attention", "generate", *args, "--demos", "8",
         "--out", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert result.returncode != 0 and len(errors) == 1, result.stderr
    assert not out.exists()
    return errors[0]
