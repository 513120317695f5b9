"""Running a reproduction plan (:mod:`lit_attention.runs.plan`): the cells the records lack are
trained and tested in the grid's run folders, here or by workers sharing them through a
storage, and ``docs/results`` is rendered anew from every record."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from lit_attention.report.records import Record
from lit_attention.runs.grid import _grid_study
from lit_attention.runs.plan import (
    CELL_COST,
    UNTESTED,
    VALIDATION,
    Cell,
    PlanError,
    load_plan,
    measured_costs,
    missing_cost,
    missing_settings,
    run_dir,
    select,
)

# --- running the missing cells --------------------------------------------------------------
PROJECT_ROOT = Path(__file__).resolve().parents[2]
DOCS_RECORDS = PROJECT_ROOT / "docs" / "records.jsonl"
DOCS_RESULTS = PROJECT_ROOT / "docs" / "results"
WAIT_SECONDS = 30  # how often a cell polls for the checkpoint another worker trains for it


def pending_cells(cells: Sequence[Cell], records: Sequence[Record], out: Path,
                  ) -> list[tuple[Cell, list[str]]]:  # fmt: skip
    """The cells to run with their missing settings: those the records lack, and the cells
    whose checkpoint one of them needs where no run folder holds it any more."""
    pending = {c: missing_settings(c, records) for c in cells}
    pending = {c: s for c, s in pending.items() if s}
    for cell in list(pending):
        for group in cell.needs.values():
            needed = provider(cells, cell, group)
            if not (run_dir(out, needed) / "result.json").is_file():
                pending.setdefault(needed, list(needed.settings))
    return [(c, pending[c]) for c in cells if c in pending]


def provider(cells: Sequence[Cell], cell: Cell, group: str) -> Cell:
    """The cell of ``group`` whose checkpoint ``cell`` takes: its own seed's, else the first."""
    candidates = [c for c in cells if c.group == group]
    return next((c for c in candidates if c.seed == cell.seed), candidates[0])


def known_records(records_file: Path, out: Path) -> list[Record]:
    """The published records and those of the plan's run folders (the fresh ones first)."""
    from lit_attention.report.record_store import load_all

    paths = [p for p in (out, records_file) if p.exists()]
    return load_all(paths)[0] if paths else []


def run_cell(cell: Cell, settings: Sequence[str], cells: Sequence[Cell], out: Path,
             label: str, log) -> float:  # fmt: skip
    """Train (or resume) one cell and test it under ``settings``; its success rate (0 for a
    run without a test). Its wall-clock seconds go to :data:`CELL_COST` in its folder."""
    import time

    from lit_attention.runs.grid import Experiment, _evaluate_setting, _result_name, _train

    start = time.perf_counter()
    extra = [*cell.data_args(), *_needed_args(cell, cells, out, log), *cell.fit_args]
    folder = run_dir(out, cell)
    if cell.kind == "dagger":
        _run_dagger(cell, extra, folder, label, log)
    else:
        experiment = Experiment(cell.config, cell.overrides[0] if cell.overrides else None)
        _train(experiment, cell.seed, out / cell.group, extra, label, log)
    for setting in settings:
        if setting == VALIDATION:
            _evaluate_on_validation(folder)
        elif setting != UNTESTED:
            _evaluate_setting(folder, setting, _result_name(setting))
    cost = folder / CELL_COST
    if not cost.is_file():
        from lit_attention.data.writing import atomic_write_json

        atomic_write_json(cost, {"seconds": time.perf_counter() - start})
    result = json.loads((folder / "result.json").read_text())
    return float(result.get("success_rate", 0.0))


def _evaluate_on_validation(folder: Path) -> None:
    """The run's best checkpoint on the validation episodes (what the plan's choices between
    runs, such as a family's DART level, are made on), once."""
    from lit_attention.runs.evaluation import evaluate_on_validation

    out = folder / f"result_{VALIDATION}.json"
    if not out.is_file():
        main = json.loads((folder / "result.json").read_text())
        evaluate_on_validation(main["checkpoint"], main["data"], out=out)


def _needed_args(cell: Cell, cells: Sequence[Cell], out: Path, log) -> list[str]:
    """``--OPTION CHECKPOINT`` for each part the cell takes from another group's run,
    waiting for a run another worker is training."""
    import time

    args = []
    for option, group in cell.needs.items():
        result = run_dir(out, provider(cells, cell, group)) / "result.json"
        while not result.is_file():
            log(f"{cell.name}: waiting for {result} ({option}) ...")
            time.sleep(WAIT_SECONDS)
        args += [f"--{option}", json.loads(result.read_text())["checkpoint"]]
    return args


def _run_dagger(cell: Cell, extra: list[str], folder: Path, label: str, log) -> None:
    from lit_attention.runs.dagger import DaggerConfig, run_dagger

    config = DaggerConfig(
        configs=(str(cell.config), *map(str, cell.overrides)),
        rounds=int(cell.dagger["rounds"]), episodes=int(cell.dagger["episodes"]),
        beta=float(cell.dagger.get("beta", 0.0)),
        warm_start=bool(cell.dagger.get("warm_start", False)),
        fit_args=(*extra, "--seed_everything", str(cell.seed)),
    )  # fmt: skip
    log(f"{label}: DAgger, {config.rounds} rounds ...")
    run_dagger(config, folder, log=log)


def make_datasets(pending: Sequence[tuple[Cell, list[str]]], log) -> None:
    """Generate every dataset the pending cells train on that is not there yet, once, before
    any worker starts (two workers must never write one dataset)."""
    from datamodules.demonstrations import DemonstrationDataModule

    for data in {json.dumps(c.data, sort_keys=True): c.data for c, _ in pending}.values():
        if not Path(data["root"]).exists():
            log(f"generating {data['root']} ...")
            DemonstrationDataModule(**data).prepare_data()


def render_docs(records_file: Path, out: Path, docs: Path, readme: Path | None, log) -> None:
    """Render the report of every record (the published ones and the plan's) into ``docs``,
    store them all in ``records_file`` and refresh the README's headline."""
    import shutil
    import tempfile

    from lit_attention.report.tables import write_report

    paths = [p for p in (out, records_file) if p.exists()]
    with tempfile.TemporaryDirectory(dir=docs.parent) as tmp:
        written = write_report(paths, Path(tmp), readme=readme, log=log)
        shutil.move(str(Path(tmp) / "records.jsonl"), records_file)
        for stale in docs.glob("*"):
            if stale.suffix in (".md", ".png"):
                stale.unlink()
        for path in written:
            if path.parent == Path(tmp) and path.exists():
                shutil.move(str(path), docs / path.name)


def run_plan(plan: str | Path, out: str | Path, only: Sequence[str] = (), jobs: int = 1,
             storage: str | None = None, worker: bool = False, dry_run: bool = False,
             records_file: Path = DOCS_RECORDS, docs: Path = DOCS_RESULTS,
             readme: Path | None = PROJECT_ROOT / "README.md", log=print) -> list[str]:  # fmt: skip
    """Train and test the plan's cells that the records do not hold (``dry_run``: only list
    them with their costs), then render ``docs`` from every record; returns the list's lines
    (a dry run) or the names of the cells run. ``jobs`` above 1 runs that many workers here
    through ``storage`` (a SQLite file in ``out`` unless given); ``worker``: only work on
    the cells of a plan shared through ``storage``, rendering nothing."""
    records_file = Path(records_file)
    if not dry_run and not worker:
        docs.mkdir(parents=True, exist_ok=True)  # an unwritable place fails before any run
    if jobs < 1:
        raise PlanError(f"--jobs must be at least 1, got {jobs}")
    if worker and storage is None:
        raise PlanError("--worker shares a plan's cells through --storage URL; pass one")
    out = Path(out)
    cells = select(load_plan(plan), only)
    records = known_records(records_file, out)
    pending = pending_cells(cells, records, out)
    if dry_run:
        measured = measured_costs(out, cells)
        costed = [(c, s, *missing_cost(c, s, records, measured, out)) for c, s in pending]
        lines = dry_run_lines(costed, len(cells))
        for line in lines:
            log(line)
        return lines
    if not worker:
        make_datasets(pending, log)
    if jobs > 1 and not worker:
        _run_workers(plan, cells, out, only, jobs,
                     storage or f"sqlite:///{out.resolve()}/plan.db", records_file, docs,
                     readme, log)  # fmt: skip
    else:
        _work(cells, pending, out, storage, log)
    if not worker:
        render_docs(records_file, out, docs, readme, log)
    return [cell.name for cell, _ in pending]


def _work(cells: Sequence[Cell], pending: Sequence[tuple[Cell, list[str]]], out: Path,
          storage: str | None, log) -> None:  # fmt: skip
    """Run the pending cells here, one after another, or those a shared study hands this
    worker (its cells are every cell of the selection, so that a worker joining later, which
    finds more of them held, joins the same study; a held one is passed over)."""
    from lit_attention.runs.grid import HEARTBEAT_SECONDS, _work_shared

    todo = dict(pending)
    if storage is None:
        for index, (cell, settings) in enumerate(pending):
            run_cell(cell, settings, cells, out, f"cell {index + 1}/{len(pending)} {cell.name}",
                     log)  # fmt: skip
        return

    def shared_cell(index: int) -> float:
        cell = cells[index]
        if cell not in todo:
            return 0.0
        return run_cell(cell, todo[cell], cells, out, f"cell {index + 1}/{len(cells)} "
                        f"{cell.name}", log)  # fmt: skip

    _work_shared(_definition(cells, out), shared_cell, storage, HEARTBEAT_SECONDS, log)


def _definition(cells: Sequence[Cell], out: Path) -> dict:
    """What names a plan's shared study: its selected cells and where they run."""
    return {"cells": [c.name for c in cells], "out": str(out), "plan": True}


def _run_workers(plan, cells: Sequence[Cell], out: Path, only, jobs: int, storage: str,
                 records_file: Path, docs: Path, readme: Path | None, log) -> None:  # fmt: skip
    """``jobs`` worker processes on this machine, each with its share of the cores; the
    report is rendered anew whenever a cell finishes."""
    import os
    import subprocess
    import sys
    import time

    out.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-m", "lit_attention", "reproduce", "--plan", str(plan),
               "--out", str(out), "--storage", storage, "--worker"]  # fmt: skip
    command += [arg for table in only for arg in ("--only", table)]
    threads = str(max(1, (os.cpu_count() or 1) // jobs))
    env = {
        **os.environ,
        "OMP_NUM_THREADS": threads,
        "MKL_NUM_THREADS": threads,
        "PYTHONUNBUFFERED": "1",
    }  # fmt: skip  (each worker's lines as they come)
    from lit_attention.runs.grid import HEARTBEAT_SECONDS

    # The study (and a SQLite file's tables) made once here: two workers making them at once
    # would collide.
    _grid_study(_definition(cells, out), storage, HEARTBEAT_SECONDS)
    workers = [subprocess.Popen(command, env=env) for _ in range(jobs)]
    finished = _finished(out)
    try:
        while any(w.poll() is None for w in workers):
            time.sleep(WAIT_SECONDS)
            if _finished(out) != finished:
                finished = _finished(out)
                render_docs(records_file, out, docs, readme, log)
    finally:
        for w in workers:
            if w.poll() is None:
                w.terminate()
    failed = [w.returncode for w in workers if w.returncode]
    if failed:
        from lit_attention.common.errors import ExperimentError

        raise ExperimentError(f"{len(failed)} of {jobs} plan workers failed (exit {failed[0]}); "
                              "their errors are above; rerun to resume")  # fmt: skip


def _finished(out: Path) -> int:
    return sum(1 for _ in out.rglob(CELL_COST))


def dry_run_lines(pending: Sequence[tuple[Cell, list[str], float, str]], total: int) -> list[str]:
    """The missing cells by table, each with its estimated cost, then the total."""
    lines = []
    tables = sorted({t for cell, *_ in pending for t in cell.tables}, key=_table_order)
    for table in tables:
        rows = [(c, s, sec, how) for c, s, sec, how in pending if table in c.tables]
        hours = sum(sec for _, _, sec, _ in rows) / 3600
        lines.append(f"table {table}: {len(rows)} missing cells, {hours:.1f} core-hours")
        lines += [f"  {c.name} [{', '.join(s)}]: {sec / 60:.0f} min ({how})"
                  for c, s, sec, how in rows]  # fmt: skip
    seconds = sum(sec for *_, sec, _ in pending)
    lines.append(f"{len(pending)} of {total} cells missing: {seconds / 3600:.1f} core-hours "
                 "in all (one core a cell)")  # fmt: skip
    return lines


def _table_order(key: str) -> tuple:
    parts = key.split(".")
    return (0, *map(int, parts)) if all(p.isdigit() for p in parts) else (1, math.inf, key)
