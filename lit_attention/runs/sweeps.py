"""Optuna sweeps over a crop network's window size or its keypoint (thesis chapter 6).

``run_sweep("window-size", ...)``: width and height offsets in [0, 1] mapped to [24, 128] x
[24, 96] pixels (rounded), 5 random trials then Optuna's Gaussian-process sampler (the thesis
used Ax's GP with expected improvement), objective the best validation loss, hopeless trials
pruned from the per-epoch validation loss. ``run_sweep("feature-index", ...)``: one trial per
keypoint of the DSAE (each keypoint queued once, so concurrent workers never repeat one),
objective the same.

Each trial trains the config through the same LightningCLI as ``fit`` (with the sweep's fit
arguments), in ``OUT/trials/trial_N``, without rollouts; the best trial's checkpoint is then
evaluated closed-loop on the test trajectories. The study lives in a storage: by default a
journal file in ``OUT`` (a killed sweep resumes where it stopped, and ``workers`` local
processes share it), or any Optuna RDB URL (``postgresql://...``) that workers on other
machines join by running the same command with the same ``--storage``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import lightning as L
import optuna
from optuna.trial import TrialState

from callbacks.guard import NonFiniteError
from lit_attention.data.writing import atomic_write_bytes, atomic_write_json
from lit_attention.report.summaries import sweep_table
from lit_attention.runs.study import (
    COUNTED,
    SWEEPS,
    WINDOW_HEIGHTS,
    WINDOW_WIDTHS,
    LastTrialTaken,
    Space,
    SweepError,
    counted_trials,
    enqueue_missing,
    fail_dead_trials,
    mark_worker,
    open_study,
    quiet_optuna,
    trained_before,
)

if TYPE_CHECKING:  # matplotlib is imported only to draw
    from matplotlib.axis import Axis
    from matplotlib.figure import Figure

PIXEL_AXES = {
    "width_offset": ("window width (px)", WINDOW_WIDTHS),
    "height_offset": ("window height (px)", WINDOW_HEIGHTS),
}
"""The window-size sweep's parameters (offsets in [0, 1], see ``study.window_size``) as the
pixels of the 128x96 image they stand for: an axis label and the range mapped onto [0, 1]."""
OBJECTIVE = "best val/loss"  # a trial's value, as the plots name it


class PruneOnValidation(L.Callback):
    """Reports ``val/loss`` to the trial after every validation epoch and stops a hopeless
    trial (Optuna's median pruner decides)."""

    def __init__(self, trial: optuna.Trial):
        self.trial = trial

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        value = trainer.callback_metrics.get("val/loss")
        if trainer.sanity_checking or value is None:
            return
        self.trial.report(float(value), trainer.current_epoch)
        if self.trial.should_prune():
            trainer.should_stop = True
            self.trial.set_user_attr("pruned_at_epoch", trainer.current_epoch)


def train_trial(trial: optuna.Trial, base_args: list[str], out: Path) -> float:
    """Train one trial (its ``fit_args``) through the LightningCLI; its best validation loss."""
    from callbacks.rollout import RolloutEvaluation
    from lit_attention.runs.training import build_fit, run_folder_args

    args = [
        *base_args, *trial.user_attrs["fit_args"], "--trainer.enable_progress_bar", "false",
        *run_folder_args(out, "trials", f"trial_{trial.number}"),
    ]  # fmt: skip
    cli = build_fit(args)
    trainer = cli.trainer
    trainer.callbacks[:] = [c for c in trainer.callbacks if not isinstance(c, RolloutEvaluation)]
    trainer.callbacks.append(PruneOnValidation(trial))
    start = time.monotonic()
    trainer.fit(cli.model, datamodule=cli.datamodule)
    checkpoint = trainer.checkpoint_callback
    if checkpoint is None or checkpoint.best_model_score is None:
        raise SweepError("a sweep's config needs a ModelCheckpoint monitoring val/loss")
    trial.set_user_attr("checkpoint", checkpoint.best_model_path)
    trial.set_user_attr("epochs", trainer.current_epoch)
    trial.set_user_attr("seconds", round(time.monotonic() - start, 1))
    if "pruned_at_epoch" in trial.user_attrs:
        raise optuna.TrialPruned()
    return float(checkpoint.best_model_score)


def objective(study: optuna.Study, space: Space, base_args: list[str], out: Path, trials: int,
              log: Callable[[str], None]) -> Callable[[optuna.Trial], float]:  # fmt: skip
    """One trial as ``Study.optimize`` runs it (which keeps an RDB storage's heartbeat):
    trained, or the value of a trial that trained the same arguments."""

    def run(trial: optuna.Trial) -> float:
        mark_worker(trial)
        ahead = [t for t in study.get_trials(deepcopy=False, states=COUNTED)
                 if t.number < trial.number]  # fmt: skip
        if len(ahead) >= trials:
            raise LastTrialTaken
        trial.set_user_attr("fit_args", space.fit_args(trial))
        if (earlier := trained_before(study, trial)) is not None:  # same run, same result
            for key in ("checkpoint", "epochs", "window"):
                if key in earlier.user_attrs:
                    trial.set_user_attr(key, earlier.user_attrs[key])
            trial.set_user_attr("repeat_of", earlier.number)
            log(f"trial {trial.number}: repeats trial {earlier.number} {trial.params}")
            if earlier.state == TrialState.PRUNED:
                raise optuna.TrialPruned()
            return earlier.value
        try:
            value = train_trial(trial, base_args, out)
        except optuna.TrialPruned:
            log(f"trial {trial.number}: pruned {trial.params}")
            raise
        except NonFiniteError as error:  # a diverged trial: failed, and another one runs
            trial.set_user_attr("diverged", str(error))
            log(f"trial {trial.number}: failed {trial.params}: {error}")
            raise
        log(f"trial {trial.number}: val/loss {value:.5f} {trial.params}")
        return value

    return run


def work(study: optuna.Study, space: Space, base_args: list[str], out: Path, trials: int,
         log: Callable[[str], None] = print) -> None:  # fmt: skip
    """Run trials until the study holds ``trials`` of them (finished, pruned or running);
    enqueued (waiting) trials are taken first."""
    run = objective(study, space, base_args, out, trials, log)
    while counted_trials(study) < trials:
        try:
            with quiet_optuna():
                study.optimize(run, n_trials=1)
        except LastTrialTaken:
            break
        except NonFiniteError:
            diverged = [t for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
                        if "diverged" in t.user_attrs]  # fmt: skip
            if len(diverged) >= trials:
                raise SweepError(f"{len(diverged)} trials diverged; see the lines above") from None


def run_sweep(
    kind: str,
    config: str | Path,
    out: str | Path,
    trials: int | None = None,
    storage: str | None = None,
    study_name: str | None = None,
    workers: int = 1,
    fit_args: Sequence[str] = (),
    keypoints: int = 64,
    seed: int = 0,
    evaluate: bool = True,
    worker_only: bool = False,
    enqueue: Sequence[dict] = (),
    log: Callable[[str], None] = print,
) -> dict:
    """Run (or resume, or join) a sweep and summarise it; returns the summary. ``enqueue``:
    parameters of the first trials of a new study (``bench/sweep.py`` fixes them)."""
    if kind not in SWEEPS:
        raise SweepError(f"unknown sweep {kind!r}; choose one of {', '.join(SWEEPS)}")
    config, out = Path(config), Path(out)
    if not config.is_file():
        raise SweepError(f"config {config} does not exist")
    if workers < 1:
        raise SweepError(f"--workers must be at least 1, got {workers}")
    space = Space(kind, keypoints)
    trials = space.default_trials() if trials is None else trials
    if trials < 1:
        raise SweepError(f"--trials must be at least 1, got {trials}")
    if kind == "feature-index" and trials > keypoints:
        raise SweepError(f"--trials {trials} exceeds the {keypoints} keypoints to try")
    name = study_name or f"{kind}-{config.stem}"
    base_args = ["--config", str(config), *fit_args]
    definition = {"sweep": kind, "config": str(config), "fit_args": list(fit_args),
                  "trials": trials, "keypoints": keypoints}  # fmt: skip
    study = open_study(space, out, storage, name, definition, seed)
    if enqueue and not study.get_trials(deepcopy=False):
        for params in enqueue:
            study.enqueue_trial(params)
    if (dead := fail_dead_trials(study)) and not worker_only:
        log(f"{dead} trials of a killed sweep will run again")
    if not worker_only and (grid := space.grid(seed)) is not None:
        enqueue_missing(study, grid, trials)
    if workers == 1:
        work(study, space, base_args, out, trials, log)
    else:
        _run_workers(kind, config, out, trials, storage, name, workers, fit_args, keypoints, seed)
    if worker_only:
        return {}
    return summarise(study, space, out, evaluate, log)


def _run_workers(kind, config, out, trials, storage, name, workers, fit_args, keypoints, seed):
    """``workers`` local processes on the same study, each with a share of the cores."""

    def command(worker: int) -> list[str]:
        return [
            sys.executable, "-m", "lit_attention", "sweep", kind, "--config", str(config),
            "--out", str(out), "--trials", str(trials), "--study", name, "--keypoints",
            str(keypoints), "--seed", str(seed + worker),  # each worker samples its own
            "--worker", *(["--storage", storage] if storage else []), "--", *fit_args,
        ]  # fmt: skip

    threads = str(max(1, (os.cpu_count() or 1) // workers))
    env = {**os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
    processes = [subprocess.Popen(command(i), env=env) for i in range(workers)]
    codes = [process.wait() for process in processes]
    if any(codes):
        raise SweepError(f"sweep workers exited with {codes}; see the output above")


def summarise(study: optuna.Study, space: Space, out: Path, evaluate: bool, log) -> dict:
    """The results table, the plots and (once) the best trial's closed-loop evaluation."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not complete:
        raise SweepError(f"the study {study.study_name!r} has no completed trial")
    best = study.best_trial
    summary = {
        "study": study.study_name,
        "best_trial": best.number,
        "best_value": best.value,
        "best_params": best.params,
        "best_window": best.user_attrs.get("window"),
        "best_checkpoint": best.user_attrs.get("checkpoint"),
        "trials": [_trial_row(t) for t in study.get_trials(deepcopy=False)],
    }
    result_path = out / "best_result.json"
    if evaluate and best.user_attrs.get("checkpoint"):
        from lit_attention.runs.evaluation import evaluate_checkpoint

        if (
            not result_path.is_file()
            or json.loads(result_path.read_text()).get("checkpoint")
            != best.user_attrs["checkpoint"]
        ):
            evaluate_checkpoint(best.user_attrs["checkpoint"], out=result_path, workers=2)
        result = json.loads(result_path.read_text())
        summary["best_success_rate"] = result["success_rate"]
    atomic_write_json(out / "sweep.json", summary)
    atomic_write_bytes(out / "results.md", sweep_table(summary).encode())
    _plots(study, space, out)
    log(sweep_table(summary) + f"wrote {out / 'results.md'}")
    return summary


def _trial_row(trial: optuna.trial.FrozenTrial) -> dict:
    return {
        "number": trial.number, "state": trial.state.name, "value": trial.value,
        "params": trial.params, "window": trial.user_attrs.get("window"),
        "epochs": trial.user_attrs.get("epochs"), "seconds": trial.user_attrs.get("seconds"),
    }  # fmt: skip


def _plots(study: optuna.Study, space: Space, out: Path) -> None:
    """Optuna's optimisation history and (window size) contour plots, as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as plots

    figures = {
        "optimization_history.png": lambda: _figure(
            plots.plot_optimization_history(study, target_name=OBJECTIVE)
        )
    }
    if space.kind == "window-size":
        figures["contour.png"] = lambda: contour_figure(study)
    for filename, draw in figures.items():
        try:
            with warnings.catch_warnings():  # Optuna's matplotlib plots are "experimental"
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                figure = draw()
        except (ValueError, TypeError, RuntimeError):
            continue  # too few completed trials for this plot
        figure.savefig(out / filename, dpi=100, bbox_inches="tight")
        plt.close(figure)


def _figure(axes) -> Figure:
    return axes.flat[0].figure if hasattr(axes, "flat") else axes.figure


def contour_figure(study: optuna.Study) -> Figure:
    """Optuna's contour plot of a window-size study with its axes in pixels of the 128x96
    image: the sampler's offsets map linearly onto window widths and heights, so the contours
    stand as drawn and only the ticks and labels change."""
    from optuna.visualization import matplotlib as plots

    axes = plots.plot_contour(study, target_name=OBJECTIVE)  # width and height sorted by name
    for ax in axes.flat if hasattr(axes, "flat") else [axes]:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_label_text() in PIXEL_AXES:
                _offsets_in_pixels(axis)
    return _figure(axes)


def _offsets_in_pixels(axis: Axis) -> None:
    """Ticks at round pixel values on an axis of offsets, and its label in pixels."""
    from matplotlib.ticker import MaxNLocator

    label, (low, high) = PIXEL_AXES[axis.get_label_text()]
    pixels = [p for p in MaxNLocator(6, integer=True).tick_values(low, high) if low <= p <= high]
    limits = axis.get_view_interval()
    axis.set_ticks([(p - low) / (high - low) for p in pixels], labels=[f"{p:.0f}" for p in pixels])
    axis.set_view_interval(*limits, ignore=True)  # ticks do not widen Optuna's range
    axis.set_label_text(label)
