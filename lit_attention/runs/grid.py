"""Grids of training runs: what ``lit-attention reproduce`` runs.

Every config (with each override) is trained with every seed, each run in its own folder, each
best checkpoint evaluated under every test-distractor setting, then one results table.

A run is built in ``OUT/NAME/seedN.partial/`` and renamed ``seedN/`` once its ``result.json``
exists, so a folder without ``.partial`` is always complete. Rerunning the same grid skips the
finished runs, resumes a killed one from its ``last.ckpt`` and restarts one killed before its
first epoch from scratch. Runs are fitted in this process, through
:mod:`lit_attention.runs.training` like every other fit.

With ``storage`` (an Optuna RDB URL, as the sweeps use) the grid's cells (config x override x
seed) are the trials of a study that any number of workers on any number of machines share,
each writing into the same ``OUT`` (a shared file system): every cell is queued once, a worker
takes the next waiting one, and a worker that stops sending heartbeats (killed, its machine
gone) has its cell queued again, to be resumed from its ``last.ckpt`` by another.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path

from lit_attention.common.errors import ExperimentError, config_error_line
from lit_attention.data.cache import open_dataset
from lit_attention.data.writing import atomic_write_bytes, atomic_write_json
from lit_attention.eval.episodes import test_episodes
from lit_attention.eval.progress import episode_bar
from lit_attention.report.statistics import aggregate, load_results, markdown_table
from lit_attention.runs.evaluation import (
    DEFAULT_SETTING,
    RESULT,
    checkpoint_result,
    evaluate_checkpoint,
)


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


HEARTBEAT_SECONDS = 60  # a shared grid's workers report alive this often; dead after 3x


def run_grid(
    configs: Sequence[str | Path],
    seeds: Sequence[int],
    out: str | Path,
    overrides: Sequence[str | Path | None] = (None,),
    settings: Sequence[str] = (DEFAULT_SETTING,),
    extra: Sequence[str] = (),
    log: Callable[[str], None] = print,
    storage: str | None = None,
    worker_only: bool = False,
    heartbeat: int = HEARTBEAT_SECONDS,
) -> list[dict]:
    """Train configs x overrides x seeds (skipping finished runs), evaluate each best
    checkpoint under every test-distractor setting, and tabulate; returns the table rows.
    With ``storage`` the cells are shared with other workers of the same grid (``worker_only``:
    work, and leave the table to the others)."""
    from lit_attention.runs.configs import shipped_config

    out = Path(out)
    experiments = [
        Experiment(Path(shipped_config(str(c))), Path(shipped_config(str(o))) if o else None)
        for c in configs
        for o in overrides
    ]
    for path in [e.config for e in experiments] + [e.override for e in experiments]:
        if path is not None and not path.is_file():
            raise ValueError(f"config {path} does not exist")
    _refuse_repeats([e.name for e in experiments], "run folder", "configs of the same file name")
    _refuse_repeats([str(seed) for seed in seeds], "seed", "--seeds names it twice")
    cells = [(experiment, seed) for experiment in experiments for seed in seeds]
    for experiment in experiments:
        _check_config(experiment, extra, settings)

    def run_cell(index: int) -> float:
        experiment, seed = cells[index]
        label = f"run {index + 1}/{len(cells)} {experiment.name} seed {seed}"
        run_dir = _train(experiment, seed, out, extra, label, log)
        for setting in settings:
            _evaluate_setting(run_dir, setting, _result_name(setting))
        return float(json.loads((run_dir / RESULT).read_text()).get("success_rate", 0.0))

    if storage is None:
        for index in range(len(cells)):
            run_cell(index)
    else:
        names = [f"{experiment.name} seed {seed}" for experiment, seed in cells]
        definition = {"cells": names, "settings": list(settings), "extra": list(extra),
                      "out": str(out)}  # fmt: skip
        _work_shared(definition, run_cell, storage, heartbeat, log)
        if worker_only:
            return []
    return _tabulate(experiments, seeds, settings, out, log)


def _check_config(experiment: Experiment, extra: Sequence[str], settings: Sequence[str]) -> None:
    """Refuse a config that cannot be parsed, or a test-distractor setting its dataset's task
    does not offer, before any run of the grid trains."""
    from lit_attention.runs.training import check_fit

    args = [*experiment.config_args(), *extra]
    try:
        root = check_fit(args).root
        if (root / "manifest.json").is_file():  # else the first fit generates it
            dataset = open_dataset(root, verify=False)
            for setting in settings:
                test_episodes(dataset, trajectories=1, test_distractors=setting)
    except Exception as error:
        reason = config_error_line(error, args)
        raise ExperimentError(f"{experiment.name}: {reason}; no run was started") from error


def _refuse_repeats(names: list[str], what: str, where: str) -> None:
    """Two cells of one folder would be one run counted twice."""
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"two cells of the grid would share the {what} {repeated[0]!r} "
                         f"({where})")  # fmt: skip


def _result_name(setting: str) -> str:
    return RESULT if setting == DEFAULT_SETTING else f"result_{setting}.json"


def _tabulate(experiments, seeds, settings, out: Path, log) -> list[dict]:
    rows = []
    for experiment in experiments:
        run_dirs = [out / experiment.name / f"seed{seed}" for seed in seeds]
        for setting in settings:
            name = experiment.name + ("" if setting == DEFAULT_SETTING else f" [{setting}]")
            rows.append(aggregate(name, load_results(run_dirs, _result_name(setting))))
    table = markdown_table(rows)
    atomic_write_bytes(out / "results.md", table.encode())
    atomic_write_json(out / "results.json", rows)
    log(table + f"wrote the table: {out / 'results.md'} (and {out / 'results.json'})")
    return rows


# --- a grid shared by workers through an Optuna RDB storage ---------------------------------
def _work_shared(definition: dict, run_cell, storage_url: str, heartbeat: int, log) -> None:
    """Take waiting cells until none waits and none runs; a cell's trial is told what
    ``run_cell`` returns (the run's success rate)."""
    import optuna
    from optuna.trial import TrialState

    storage, study = _grid_study(definition, storage_url, heartbeat)
    while True:
        with warnings.catch_warnings():  # Optuna's heartbeat API is "experimental"
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)  # cells of dead workers wait again
        if not study.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
            if not study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
                return
            time.sleep(min(heartbeat, 5))  # a running cell may yet be queued again
            continue
        with warnings.catch_warnings():  # our own thread beats the heart, not optimize()
            warnings.filterwarnings("ignore", "Heartbeat of storage", UserWarning)
            trial = study.ask()
        # At once: a RUNNING trial that never beat is never failed as stale, so a kill
        # before the first beat would hold its cell forever.
        storage.record_heartbeat(trial._trial_id)
        cell = trial.user_attrs.get("cell")  # set when the cell was queued (and requeued)
        if cell is None or _held_before(study, trial.number, cell):
            trial.set_user_attr("skipped", "another worker took the last cell")
            study.tell(trial, state=TrialState.FAIL)  # never retried: it held no cell
            continue
        trial.suggest_int("cell", 0, len(definition["cells"]) - 1)  # the queued value
        trial.set_user_attr("host", os.uname().nodename)
        trial.set_user_attr("pid", os.getpid())
        with _beating(storage, trial._trial_id, heartbeat):
            try:
                value = run_cell(cell)
            except Exception:
                study.tell(trial, state=TrialState.FAIL)
                raise
        study.tell(trial, value)


def _grid_study(definition: dict, url: str, heartbeat: int):
    """The grid's study (named after its definition, so the same command joins it), with
    every cell queued once."""
    import optuna

    from lit_attention.runs.study import SweepError

    digest = hashlib.sha256(json.dumps(definition, sort_keys=True).encode()).hexdigest()[:12]
    try:
        with warnings.catch_warnings():  # Optuna's heartbeat API is "experimental"
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            retry = optuna.storages.RetryHeartbeatStaleTrialCallback()
        storage = optuna.storages.RDBStorage(
            url, heartbeat_interval=heartbeat, grace_period=3 * heartbeat,
            heartbeat_stale_trial_callback=retry,
        )  # fmt: skip
        study = optuna.create_study(
            study_name=f"grid-{digest}", storage=storage, direction="maximize",
            load_if_exists=True,
        )  # fmt: skip
    except Exception as error:  # SQLAlchemy's errors: an unreachable or refused server
        raise SweepError(f"cannot reach the grid storage {url}: "
                         f"{str(error).splitlines()[0]}") from None  # fmt: skip
    from optuna.trial import TrialState

    # A failed trial holds no cell: a cell whose run raised is queued again by the next run.
    states = (TrialState.WAITING, TrialState.RUNNING, TrialState.COMPLETE)
    held = {t.user_attrs.get("cell") for t in study.get_trials(deepcopy=False, states=states)}
    for cell, run in enumerate(definition["cells"]):
        if cell not in held:
            study.enqueue_trial({"cell": cell}, user_attrs={"cell": cell, "run": run})
    return storage, study


def _held_before(study, number: int, cell: int) -> bool:
    """Whether an earlier trial runs or ran this cell (two workers queued it at once)."""
    from optuna.trial import TrialState

    states = (TrialState.RUNNING, TrialState.COMPLETE)
    return any(
        t.number < number and t.user_attrs.get("cell") == cell
        for t in study.get_trials(deepcopy=False, states=states)
    )


@contextmanager
def _beating(storage, trial_id: int, seconds: int) -> Iterator[None]:
    """Record the trial's heartbeat every ``seconds`` while the block runs."""
    stop = threading.Event()

    def beat() -> None:
        while not stop.is_set():
            with suppress(Exception):  # a storage hiccup: beat again next time, keep beating
                storage.record_heartbeat(trial_id)
            stop.wait(seconds)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def _train(experiment: Experiment, seed: int, out: Path, extra, label: str, log) -> Path:
    """The finished run folder of one seed, training (or resuming) it if needed."""
    from lit_attention.report.summaries import figures_line, test_line

    run_dir = out / experiment.name / f"seed{seed}"
    partial = run_dir.with_name(run_dir.name + ".partial")
    if (run_dir / RESULT).is_file():
        log(f"{label}: done already ({run_dir / RESULT})")
        return run_dir
    if (partial / RESULT).is_file():  # tested before a kill: only the rename was left
        log(f"{label}: tested already ({partial / RESULT})")
    else:
        _fit_and_test(experiment, seed, out, extra, label, partial, log)
    _repoint(partial / RESULT, partial, run_dir)  # before the rename: a kill between is safe
    if run_dir.exists():
        shutil.rmtree(run_dir)
    os.replace(partial, run_dir)  # the paths printed from here on are the final ones
    summary = json.loads((run_dir / RESULT).read_text())
    if "success_rate" in summary:
        log(f"{label}: final " + test_line(summary, summary["checkpoint"], run_dir / RESULT))
    else:
        log(f"{label}: " + figures_line(summary, run_dir / RESULT))
    return run_dir


def _fit_and_test(experiment: Experiment, seed: int, out: Path, extra, label: str,
                  partial: Path, log) -> None:  # fmt: skip
    """Train one seed in ``partial`` (resuming its ``last.ckpt``, reusing a finished fit)
    and test its best checkpoint into ``partial/result.json``."""
    from lit_attention.runs.training import FIT_FINISHED, build_fit, run_folder_args

    last = partial / "checkpoints" / "last.ckpt"
    resume = last if last.is_file() else None
    if partial.exists() and resume is None:
        shutil.rmtree(partial)  # killed before its first epoch: nothing worth keeping
    if (partial / FIT_FINISHED).is_file():
        log(f"{label}: fit finished already; testing its best checkpoint ...")
    else:
        log(f"{label}: {f'resuming from {last}' if resume else 'training'} ...")
    args = [
        *experiment.config_args(), "--seed_everything", str(seed),
        *run_folder_args(out, experiment.name, partial.name), *extra,
    ]  # fmt: skip
    try:
        cli = build_fit(args)
        best = cli.fit_once(resume)["best"]
        if not best:
            raise ExperimentError("a grid's config needs a ModelCheckpoint with a monitor")
        if cli.rollouts() is None:  # a DSAE: judged on the validation figures it recorded
            checkpoint_result(best, partial / RESULT)
        else:
            cli.test_best(partial / RESULT, best)
    except Exception as error:  # any failure of one run stops the grid with its name
        reason = config_error_line(error, args)
        where = f"; see {partial}" if partial.exists() else ""  # a bad config writes nothing
        raise ExperimentError(f"training {label} failed ({reason}){where}") from error


def _repoint(result_path: Path, old: Path, new: Path) -> None:
    """Make a renamed run's result name its checkpoint at the new place."""
    result = json.loads(result_path.read_text())
    checkpoint = result.get("checkpoint", "")
    if checkpoint.startswith(str(old)):
        result["checkpoint"] = str(new) + checkpoint[len(str(old)) :]
        atomic_write_json(result_path, result)


def _evaluate_setting(run_dir: Path, setting: str, filename: str) -> None:
    """Evaluate a run's best checkpoint under another distractor setting, once. A setting that
    gives the very episodes of the run's own evaluation (``none`` on a dataset without
    distractors) is not rolled out again: a policy's rollouts are deterministic, so its result
    is the run's own, copied."""
    if (run_dir / filename).is_file():
        return
    main = json.loads((run_dir / RESULT).read_text())
    dataset = open_dataset(main["data"], verify=False)
    if test_episodes(dataset, test_distractors=setting) == test_episodes(dataset):
        atomic_write_json(run_dir / filename, {**main, "test_distractors": setting})
        return
    evaluate_checkpoint(
        main["checkpoint"], data=main["data"], test_distractors=setting,
        out=run_dir / filename, progress=episode_bar(f"test trajectories, {setting}", leave=False),
    )  # fmt: skip
