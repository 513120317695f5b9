"""``lit-attention robustness``: checkpoints under every perturbation factor and strength.

Each checkpoint runs its dataset's first ``trajectories`` test trajectories unperturbed and
then under each factor its task offers (:mod:`lit_attention.sim.perturb`) at each strength,
the same start offsets every time, so each perturbed cell pairs episode by episode with the
unperturbed one (an exact McNemar test). Every cell also records where the policy looked
(:mod:`lit_attention.eval.grounding`). A cell's ``result.json`` payload goes to
``OUT/RUN/result_FACTOR_sS.json`` (``result_unperturbed.json``, marked as the suite's own) as
soon as it is measured, so a killed run resumes with the cells it has (and refuses cells
measured with other trajectories, seed or data); ``report`` reads them all as records of
their own condition, never as the run's test, and the table and heatmap come from
:mod:`lit_attention.report.robustness`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from lit_attention.common.checkpoints import read_checkpoint
from lit_attention.data.cache import open_dataset
from lit_attention.data.writing import atomic_write_bytes, atomic_write_json
from lit_attention.eval.progress import cell_bar
from lit_attention.report.robustness import (
    UNPERTURBED,
    heatmap_png,
    robustness_rows,
    robustness_table,
)
from lit_attention.runs.evaluation import evaluate_checkpoint
from lit_attention.sim.perturb import STRENGTHS, factors_for, perturbation

ROBUSTNESS_TRAJECTORIES = 100  # test trajectories a cell runs by default: +/-10 points at 50%


@dataclass(frozen=True)
class Cell:
    """One checkpoint under one factor at one strength (``unperturbed``: strength 0)."""

    checkpoint: Path
    folder: Path  # where its result goes: OUT/RUN
    factor: str
    strength: int

    @property
    def result(self) -> Path:
        name = UNPERTURBED if self.factor == UNPERTURBED else f"{self.factor}_s{self.strength}"
        return self.folder / f"result_{name}.json"


def run_label(checkpoint: Path) -> str:
    """A checkpoint's folder name under OUT: its run folder's path below ``results`` (or its
    last three parts) and its own name, joined with ``-``:
    ``plan-dart04-coord32-attention_coord_32x24-seed0-best-epoch=25``."""
    run = checkpoint.resolve().parent.parent  # RUN/checkpoints/best-...ckpt
    parts = run.parts[run.parts.index("results") + 1 :] if "results" in run.parts else ()
    return "-".join([*(parts or run.parts[-3:]), checkpoint.stem])


def _check_measured(cell: Cell, trajectories: int, seed: int, root: Path) -> None:
    """Refuse a cell measured before with other settings: a resumed suite must not mix them."""
    result = json.loads(cell.result.read_text())
    change = result.get("perturbation") or {}
    was = (result.get("episodes_count"), change.get("seed", seed), Path(result["data"]).resolve())
    if was != (trajectories, seed, root.resolve()):
        raise ValueError(
            f"{cell.result} was measured with {was[0]} trajectories, seed {was[1]} on {was[2]}; "
            f"this suite asks for {trajectories}, seed {seed} on {root}: choose another --out"
        )


def task_kind(checkpoint: Path, data: Path | None) -> tuple[str, Path]:
    """The task a checkpoint was trained on and the dataset it is tested on."""
    stored = read_checkpoint(checkpoint, option="--ckpt")
    root = data or stored.get("datamodule_hyper_parameters", {}).get("root")
    if root is None:
        raise ValueError(f"{checkpoint} does not name its dataset; pass --data DIR")
    return open_dataset(root, verify=False).task.kind, Path(root)


def plan_cells(
    checkpoints: Sequence[Path], factors: Sequence[str] | None, strengths: Sequence[int],
    out: Path, data: Path | None = None, seed: int = 0,
) -> list[Cell]:  # fmt: skip
    """Every cell of the suite, checked before any is run: an unknown factor, a strength out
    of range or a factor a checkpoint's task does not offer is refused in one line."""
    cells = []
    for checkpoint in dict.fromkeys(checkpoints):
        kind, _ = task_kind(checkpoint, data)
        chosen = list(dict.fromkeys(factors or factors_for(kind)))
        folder = out / run_label(checkpoint)
        cells.append(Cell(checkpoint, folder, UNPERTURBED, 0))
        for factor in chosen:
            for strength in dict.fromkeys(strengths):
                perturbation(factor, strength, kind, seed)  # raises for a bad name or value
                cells.append(Cell(checkpoint, folder, factor, strength))
    return cells


def run_robustness(
    checkpoints: Sequence[str | Path],
    out: str | Path,
    factors: Sequence[str] | None = None,
    strengths: Sequence[int] = STRENGTHS,
    trajectories: int = ROBUSTNESS_TRAJECTORIES,
    workers: int = 2,
    data: str | Path | None = None,
    seed: int = 0,
    log: Callable[[str], None] = print,
    quiet: bool = False,
) -> list[dict]:
    """Measure every missing cell, then write ``OUT/robustness.md`` and
    ``OUT/robustness.png``; the table's rows."""
    out, data = Path(out), None if data is None else Path(data)
    checkpoints = [Path(c) for c in checkpoints]
    cells = plan_cells(checkpoints, factors, strengths, out, data, seed)
    for cell in (c for c in cells if c.result.is_file()):
        _check_measured(cell, trajectories, seed, task_kind(cell.checkpoint, data)[1])
    missing = [c for c in cells if not c.result.is_file()]
    log(f"{len(cells)} cells ({len(checkpoints)} checkpoints), {len(cells) - len(missing)} "
        f"done already; {len(missing)} to run at {trajectories} trajectories each")  # fmt: skip
    advance = cell_bar("robustness cells", len(missing), disable=quiet)
    for cell in missing:
        kind, root = task_kind(cell.checkpoint, data)
        change = None if cell.factor == UNPERTURBED else perturbation(
            cell.factor, cell.strength, kind, seed)  # fmt: skip
        cell.folder.mkdir(parents=True, exist_ok=True)
        summary = evaluate_checkpoint(
            cell.checkpoint, data=root, trajectories=trajectories, workers=workers,
            out=None, perturbation=change, grounding=True,
        )  # fmt: skip
        if change is None:  # marked, so the records never take it for the run's own test
            summary["perturbation"] = {"factor": UNPERTURBED, "strength": 0, "seed": seed,
                                       "description": "unperturbed"}  # fmt: skip
        atomic_write_json(cell.result, summary)
        advance(1)
    results = {c: json.loads(c.result.read_text()) for c in cells}
    rows = robustness_rows([(run_label(c.checkpoint), c.factor, c.strength, r)
                            for c, r in results.items()])  # fmt: skip
    atomic_write_bytes(out / "robustness.md", robustness_table(rows).encode())
    atomic_write_bytes(out / "robustness.png", heatmap_png(rows))
    log(f"wrote {out / 'robustness.md'} and {out / 'robustness.png'}")
    return rows
