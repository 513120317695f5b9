"""Grids of training runs: what ``lit-attention reproduce`` runs.

Every config (with each override) is trained with every seed, each run in its own folder, each
best checkpoint evaluated under every test-distractor setting, then one results table.

A run is built in ``OUT/NAME/seedN.partial/`` and renamed ``seedN/`` once its ``result.json``
exists, so a folder without ``.partial`` is always complete. Rerunning the same grid skips the
finished runs, resumes a killed one from its ``last.ckpt`` and restarts one killed before its
first epoch from scratch. Runs are fitted in this process, through :mod:`lit_attention.training`
like every other fit.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from lit_attention.data.writing import atomic_write_bytes, atomic_write_json
from lit_attention.eval.report import aggregate, load_results, markdown_table
from lit_attention.evaluation import DEFAULT_SETTING, RESULT, evaluate_checkpoint


class ExperimentError(RuntimeError):
    """A run of a grid that failed; the message says which and where to look."""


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
    rows, total = [], len(experiments) * len(seeds)
    for index, experiment in enumerate(experiments):
        run_dirs = [
            _train(
                experiment, seed, out, extra, f"run {k}/{total} {experiment.name} seed {seed}", log
            )
            for k, seed in enumerate(seeds, start=index * len(seeds) + 1)
        ]
        for setting in settings:
            filename = RESULT if setting == DEFAULT_SETTING else f"result_{setting}.json"
            for run_dir in run_dirs:
                _evaluate_setting(run_dir, setting, filename)
            name = experiment.name + ("" if setting == DEFAULT_SETTING else f" [{setting}]")
            rows.append(aggregate(name, load_results(run_dirs, filename)))
    table = markdown_table(rows)
    atomic_write_bytes(out / "results.md", table.encode())
    atomic_write_json(out / "results.json", rows)
    log(table + f"wrote the table: {out / 'results.md'} (and {out / 'results.json'})")
    return rows


def _train(experiment: Experiment, seed: int, out: Path, extra, label: str, log) -> Path:
    """The finished run folder of one seed, training (or resuming) it if needed."""
    run_dir = out / experiment.name / f"seed{seed}"
    partial = run_dir.with_name(run_dir.name + ".partial")
    if (run_dir / RESULT).is_file():
        log(f"{label}: done already ({run_dir / RESULT})")
        return run_dir
    last = partial / "checkpoints" / "last.ckpt"
    resume = last if last.is_file() else None
    if partial.exists() and resume is None:
        shutil.rmtree(partial)  # killed before its first epoch: nothing worth keeping
    log(f"{label}: {f'resuming from {last}' if resume else 'training'} ...")
    from lit_attention.training import build_fit, result_line, run_folder_args

    args = [
        *experiment.config_args(), "--seed_everything", str(seed),
        *run_folder_args(out, experiment.name, partial.name), *extra,
    ]  # fmt: skip
    try:
        cli = build_fit(args)
        cli.trainer.fit(cli.model, datamodule=cli.datamodule, ckpt_path=resume)
        best = cli.best_checkpoint()
        if not best or cli.rollouts() is None:
            raise ExperimentError("a grid's config needs a ModelCheckpoint with a monitor and "
                                  "a RolloutEvaluation callback")  # fmt: skip
        summary = cli.test_best(partial / RESULT)
    except Exception as error:  # any failure of one run stops the grid with its name
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise ExperimentError(f"training {label} failed ({reason}); see {partial}") from error
    if run_dir.exists():
        shutil.rmtree(run_dir)
    os.replace(partial, run_dir)  # the paths printed from here on are the final ones
    _repoint(run_dir / RESULT, partial, run_dir)
    log(
        f"{label}: "
        + result_line(summary, run_dir / Path(best).relative_to(partial), run_dir / RESULT)
    )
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
