"""Experiments: closed-loop evaluation of a checkpoint, and grids of training runs.

:func:`evaluate_checkpoint` is what ``lit-attention evaluate`` and the post-fit test run;
:func:`run_grid` is what ``lit-attention reproduce`` runs: every config (with each override)
trained with every seed, each run in its own folder, then one results table.

A run is built in ``OUT/NAME/seedN.partial/`` and renamed ``seedN/`` once its ``result.json``
exists, so a folder without ``.partial`` is always complete. Rerunning the same grid skips the
finished runs, resumes a killed one from its ``last.ckpt`` and restarts one killed before its
first epoch from scratch.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from lit_attention.checkpoints import read_checkpoint
from lit_attention.data.cache import atomic_write_bytes, atomic_write_json, open_dataset
from lit_attention.data.inspect import write_png
from lit_attention.eval.metrics import summarise
from lit_attention.eval.report import aggregate, load_results, markdown_table
from lit_attention.eval.rollout import (
    RolloutRunner,
    check_render_settings,
    evaluate_policy,
    test_episodes,
)
from lit_attention.eval.visualise import filmstrip, gif_bytes, policy_frames
from lit_attention.models.base import POLICY_CLASS_KEY, policy_from_checkpoint

RESULT = "result.json"
DEFAULT_SETTING = "dataset"


class ExperimentError(RuntimeError):
    """A run of a grid that failed; the message says which and where to look."""


def _datamodule_state(checkpoint: dict) -> dict:
    """What the DataModule filed in the checkpoint (its render settings and task)."""
    return next(
        (v for v in checkpoint.values() if isinstance(v, dict) and "render_settings" in v), {}
    )


def evaluate_checkpoint(
    ckpt: str | Path,
    data: str | Path | None = None,
    trajectories: int | None = None,
    test_distractors: str = DEFAULT_SETTING,
    test_seed: int | None = None,
    workers: int = 1,
    steps: int | None = None,
    out: str | Path = RESULT,
    progress: Callable[[int], None] | None = None,
    films: int = 0,
) -> dict:
    """Closed-loop evaluation of a checkpoint on its dataset's test trajectories (or fresh
    ones from ``test_seed``); writes and returns the ``result.json`` payload. The checkpoint
    is read once, safely; a dataset rendered unlike the training frames is refused. With
    ``films`` the first that many episodes are also recorded (:func:`write_films`)."""
    if films < 0:
        raise ValueError(f"films must be >= 0, got {films}")
    checkpoint = read_checkpoint(ckpt)
    policy = policy_from_checkpoint(checkpoint)
    root = data or checkpoint.get("datamodule_hyper_parameters", {}).get("root")
    if root is None:
        raise ValueError(f"{ckpt} does not name its dataset; pass --data DIR")
    dataset = open_dataset(root)
    check_render_settings(_datamodule_state(checkpoint).get("render_settings"), dataset)
    task = dataset.task.with_steps(steps)
    episodes = test_episodes(dataset, trajectories, test_distractors, test_seed)
    results = evaluate_policy(policy, task, episodes, workers, progress)
    summary = summarise(results, task.success_distance)
    summary.update(
        checkpoint=str(ckpt), data=str(root), steps=task.episode_steps,
        test_distractors=test_distractors, test_seed=test_seed,
        policy=checkpoint.get(POLICY_CLASS_KEY), task=task.to_dict(),
    )  # fmt: skip
    atomic_write_json(Path(out), summary)
    write_films(policy, task, episodes[:films], Path(out))
    return summary


def write_films(policy, task, episodes: Sequence, out: Path) -> None:
    """Record each episode again, inline, and write it next to ``out`` as an animation
    (``OUT-STEM_film_NN.gif``) and an 8-frame filmstrip (``.png``), with the target marked
    and the policy's window or attention drawn."""
    with RolloutRunner(task) as runner:
        for index, spec in enumerate(episodes):
            _, observations = runner.record(policy, spec)
            frames = policy_frames(policy, observations)
            stem = out.with_name(f"{out.stem}_film_{index:02d}")
            atomic_write_bytes(stem.with_suffix(".gif"), gif_bytes(frames))
            write_png(stem.with_suffix(".png"), filmstrip(frames))


@dataclass(frozen=True)
class Experiment:
    """One row of a grid: a model config, optionally followed by an override config."""

    config: Path
    override: Path | None = None

    @property
    def name(self) -> str:
        return self.config.stem + (f"+{self.override.stem}" if self.override else "")

    def config_args(self) -> list[str]:
        args = ["--config", str(self.config)]
        return args + (["--config", str(self.override)] if self.override else [])


def run_grid(
    configs: Sequence[str | Path],
    seeds: Sequence[int],
    out: str | Path,
    overrides: Sequence[str | Path | None] = (None,),
    settings: Sequence[str] = (DEFAULT_SETTING,),
    extra: Sequence[str] = (),
    log: Callable[[str], None] = print,
) -> list[dict]:
    """Train configs x overrides x seeds (skipping finished runs), evaluate each best
    checkpoint under every test-distractor setting, and tabulate; returns the table rows."""
    out = Path(out)
    experiments = [Experiment(Path(c), Path(o) if o else None) for c in configs for o in overrides]
    for path in [e.config for e in experiments] + [e.override for e in experiments]:
        if path is not None and not path.is_file():
            raise ValueError(f"config {path} does not exist")
    rows = []
    for experiment in experiments:
        run_dirs = [_train(experiment, seed, out, extra, log) for seed in seeds]
        for setting in settings:
            filename = RESULT if setting == DEFAULT_SETTING else f"result_{setting}.json"
            for run_dir in run_dirs:
                _evaluate_setting(run_dir, setting, filename)
            name = experiment.name + ("" if setting == DEFAULT_SETTING else f" [{setting}]")
            rows.append(aggregate(name, load_results(run_dirs, filename)))
    table = markdown_table(rows)
    atomic_write_bytes(out / "results.md", table.encode())
    atomic_write_json(out / "results.json", rows)
    log(table + f"wrote {out / 'results.md'}")
    return rows


def _train(experiment: Experiment, seed: int, out: Path, extra, log) -> Path:
    """The finished run folder of one seed, training (or resuming) it if needed."""
    run_dir = out / experiment.name / f"seed{seed}"
    partial = run_dir.with_name(run_dir.name + ".partial")
    label = f"{experiment.name} seed {seed}"
    if (run_dir / RESULT).is_file():
        log(f"{label}: done already ({run_dir / RESULT})")
        return run_dir
    last = partial / "checkpoints" / "last.ckpt"
    resume = ["--ckpt_path", str(last)] if last.is_file() else []
    if partial.exists() and not resume:
        shutil.rmtree(partial)  # killed before its first epoch: nothing worth keeping
    log(f"{label}: {'resuming from ' + str(last) if resume else 'training'} ...")
    command = [
        sys.executable, "-m", "lit_attention", "fit", *experiment.config_args(),
        "--seed_everything", str(seed), "--trainer.enable_progress_bar", "false",
        "--trainer.logger.init_args.save_dir", str(out),
        "--trainer.logger.init_args.name", experiment.name,
        "--trainer.logger.init_args.version", partial.name, *resume, *extra,
    ]  # fmt: skip
    if subprocess.run(command).returncode != 0 or not (partial / RESULT).is_file():
        raise ExperimentError(f"training {label} failed; see the output above and {partial}")
    if run_dir.exists():
        shutil.rmtree(run_dir)
    os.replace(partial, run_dir)
    _repoint(run_dir / RESULT, partial, run_dir)
    return run_dir


def _repoint(result_path: Path, old: Path, new: Path) -> None:
    """Make a renamed run's result name its checkpoint at the new place."""
    result = json.loads(result_path.read_text())
    checkpoint = result.get("checkpoint", "")
    if checkpoint.startswith(str(old)):
        result["checkpoint"] = str(new) + checkpoint[len(str(old)) :]
        atomic_write_json(result_path, result)


def _evaluate_setting(run_dir: Path, setting: str, filename: str) -> None:
    """Evaluate a run's best checkpoint under another distractor setting, once."""
    if (run_dir / filename).is_file():
        return
    main = json.loads((run_dir / RESULT).read_text())
    evaluate_checkpoint(
        main["checkpoint"], data=main["data"], test_distractors=setting,
        out=run_dir / filename,
    )  # fmt: skip
