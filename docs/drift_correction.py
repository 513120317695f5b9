"""The drift-correction table and figure (docs/drift_correction.md): success by labels.

Reads the ``result.json`` of ``reproduce`` grids (one folder per protocol, ``NAME/seedN/``) and
of ``dagger`` runs (``rounds.json``, each round's test evaluation ``round_K_test.json``,
written by ``lit-attention evaluate --ckpt ROUND_BEST --out DIR/round_K_test.json`` for this
report only, and the run's own ``result.json`` for its last round: DAgger itself selects
nothing on the test trajectories). Prints a Markdown table
and writes the PNG:

    python docs/drift_correction.py --out docs/figures/drift_correction.png \\
        --grid "thesis demos=results/thesis" --grid "DART 0.4=results/dart04" \\
        --dagger "DAgger=results/dagger_{model}_s{seed}" --models attention_coord_32x24 ...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from lit_attention.report.statistics import mcnemar_p, outcomes, wilson_interval

DAGGER_NAMES = {"attention_coord_32x24": "c32", "attention_coord_64x48": "c64",
                "full_128x96": "full"}  # fmt: skip
"""The short model names of the dagger run folders (``results/dagger_c32_s0``)."""


def _grid_cell(folder: Path, model: str) -> tuple[list[dict], int | None]:
    """The test results of each seed of ``model`` in a ``reproduce`` folder, and the frames
    of the dataset it trained on."""
    runs = sorted((folder / model).glob("seed[0-9]"))
    results = [json.loads((run / "result.json").read_text()) for run in runs]
    frames = None
    if results:
        data = Path(results[0]["data"])
        data = data if data.is_absolute() else folder.parents[1] / data  # the grid's cwd
        frames = json.loads((data / "manifest.json").read_text())["counts"]["samples"]
    return results, frames


def _dagger_cells(pattern: str, model: str) -> dict[int, tuple[list[dict], int]]:
    """Per round: the test results of each seed's round checkpoint (the last round's from the
    run's own ``result.json`` where no ``round_K_test.json`` was written), and the expert
    labels."""
    cells: dict[int, tuple[list[dict], int]] = {}
    for seed in range(10):
        folder = Path(pattern.format(model=DAGGER_NAMES.get(model, model), seed=seed))
        if not (folder / "rounds.json").is_file():
            continue
        rounds = json.loads((folder / "rounds.json").read_text())["rounds"]
        for row in rounds:
            test = folder / f"round_{row['round']}_test.json"
            if not test.is_file() and row is rounds[-1]:
                test = folder / "result.json"  # the run's own test, after its last round
            if test.is_file():
                results, _ = cells.get(row["round"], ([], 0))
                result = json.loads(test.read_text())
                cells[row["round"]] = ([*results, result], row["expert_labels"])
    return cells


SERIES_STYLES = ("o-", "^--", "D:")  # one marker and line per DAgger series


def _rates(results: list[dict]) -> list[float]:
    return [100 * r["success_rate"] for r in results]


def _cell(results: list[dict]) -> str:
    """Mean +/- std over seeds (each seed), and the pooled episodes' Wilson 95% interval."""
    if not results:
        return "-"
    rates = _rates(results)
    wins = outcomes(results)
    low, high = (100 * v for v in wilson_interval(sum(wins), len(wins)))
    per_seed = ", ".join(f"{r:.0f}" for r in rates)
    return f"{np.mean(rates):.1f} +/- {np.std(rates):.1f} ({per_seed}) [{low:.0f}, {high:.0f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", action="append", default=[], help="LABEL=FOLDER")
    parser.add_argument("--dagger", action="append", default=[], help="LABEL=PATTERN")
    parser.add_argument("--models", nargs="+", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument(
        "--compare", action="append", default=[], metavar="ROW_A|ROW_B",
        help="two rows to compare with the exact McNemar test (per model)",
    )  # fmt: skip
    args = parser.parse_args()
    rows: list[tuple[str, int | None, list[list[dict]]]] = []
    for spec in args.grid:
        label, folder = spec.split("=", 1)
        cells = [_grid_cell(Path(folder), model) for model in args.models]
        frames = next((f for _, f in cells if f), None)
        rows.append((label, frames, [results for results, _ in cells]))
    for spec in args.dagger:
        label, pattern = spec.split("=", 1)
        per_model = [_dagger_cells(pattern, model) for model in args.models]
        for round_ in sorted({r for cells in per_model for r in cells}):
            frames = next(c[round_][1] for c in per_model if round_ in c)
            results = [c.get(round_, ([], 0))[0] for c in per_model]
            rows.append((f"{label} round {round_}", frames, results))
    print("| protocol | expert-labelled frames | " + " | ".join(args.models) + " |")
    print("|---|---|" + "---|" * len(args.models))
    for label, frames, results in rows:
        print(f"| {label} | {frames or '-'} | " + " | ".join(_cell(r) for r in results) + " |")
    for pair in args.compare:
        _compare(rows, args.models, *pair.split("|", 1))
    _plot([(label, f, [_rates(r) for r in results]) for label, f, results in rows],
          args.models, Path(args.out))  # fmt: skip


def _compare(rows, models: list[str], first: str, second: str) -> None:
    """The exact McNemar test of two rows, per model, pairing seed k's trajectory j."""
    by_label = {label: results for label, _, results in rows}
    for index, model in enumerate(models):
        a, b = by_label[first][index], by_label[second][index]
        if a and b and len(a) == len(b):
            p = mcnemar_p(outcomes(a), outcomes(b))
            print(f"{model}: {first} against {second}: McNemar p = {p:.3f}")


def _plot(rows, models: list[str], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(9.5, 4.2))
    series = sorted({label.split(" round")[0] for label, _, _ in rows if " round" in label})
    for index, model in enumerate(models):
        for number, name in enumerate(series):  # each DAgger run's rounds, one line
            points = [(f, np.mean(r[index]), np.std(r[index])) for label, f, r in rows
                      if r[index] and f and label.startswith(f"{name} round")]  # fmt: skip
            if points:
                x, y, e = zip(*points, strict=True)
                axis.errorbar(x, y, e, fmt=SERIES_STYLES[number % len(SERIES_STYLES)], capsize=3,
                              color=f"C{index}", label=f"{model} {name} rounds")  # fmt: skip
        points = [(f, np.mean(r[index]), np.std(r[index]), label) for label, f, r in rows
                  if r[index] and f and " round" not in label]  # fmt: skip
        if points:
            x, y, e, labels = zip(*points, strict=True)
            axis.errorbar(x, y, e, fmt="s", capsize=3, color=f"C{index}",
                          label=f"{model} demonstrations")  # fmt: skip
            for xi, yi, text in zip(x, y, labels, strict=True):  # name each set
                axis.annotate(text, (xi, yi), textcoords="offset points", xytext=(4, -10),
                              fontsize=6, color=f"C{index}")  # fmt: skip
    axis.set_xlabel("expert-labelled frames")
    axis.set_ylabel("test success (%), mean +/- std over seeds")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # off the points
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=120)


if __name__ == "__main__":
    main()
