"""``lit-attention report``: the thesis's tables rendered from ``result.json`` files.

Each cell holds the runs of its row (a model config) trained and tested as its column says,
one per training seed: the mean and standard deviation of their success rates over seeds,
the number of seeds, and all their test episodes pooled with the Wilson 95% interval; the
thesis's figure stands on the row below. A cell no run fills is shown as missing (``-``),
never filled. Where a row and the table's reference row (the full image) were evaluated on
the same test trajectories with the same seeds, an exact McNemar test on the paired episodes
says whether their difference is larger than chance. Runs trained on drift-corrected data
(``--expert-noise``) get their own copy of each table, one per noise level.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from lit_attention.data.writing import atomic_write_bytes
from lit_attention.eval.records import Record, load_records
from lit_attention.eval.report import mcnemar_p, wilson_interval
from lit_attention.eval.thesis_tables import TABLES, Column, Row, TableSpec

MISSING = "-"


def cell_records(records: list[Record], row: Row, column: Column, noise: float) -> list[Record]:
    """The runs of one cell, one per seed (the first file of a seed: ``result.json`` before
    ``result_none.json`` when both tested the same way)."""
    chosen: dict[int | None, Record] = {}
    for record in records:
        if (
            record.model == row.model
            and record.scene == column.scene
            and record.randomised_training == column.randomised_training
            and record.randomised_test == column.randomised_test
            and abs(record.train_fraction - column.train_fraction) < 1e-9
            and record.expert_noise == noise
            and record.protocol == "bc"
        ):
            chosen.setdefault(record.seed, record)
    return [chosen[seed] for seed in sorted(chosen, key=lambda s: (s is None, s))]


def format_cell(runs: list[Record]) -> str:
    """``mean +/- std (n seeds) k/N [low, high]`` in %, or the missing mark."""
    if not runs:
        return MISSING
    rates = np.array([100 * r.success_rate for r in runs])
    wins = sum(sum(r.outcomes) for r in runs)
    episodes = sum(len(r.outcomes) for r in runs)
    low, high = wilson_interval(wins, episodes)
    return (f"{rates.mean():.1f} +/- {rates.std():.1f} (n {len(runs)}) {wins}/{episodes} "
            f"[{100 * low:.0f}, {100 * high:.0f}]")  # fmt: skip


def _thesis_cell(value: float | None) -> str:
    return MISSING if value is None else f"{value:g}"


def paired_lines(spec: TableSpec, records: list[Record], noise: float) -> list[str]:
    """One line per row and column evaluated on the reference row's trajectories and seeds."""
    reference = next(row for row in spec.rows if row.model == spec.reference)
    lines = []
    for column in spec.columns:
        baseline = {r.seed: r for r in cell_records(records, reference, column, noise)}
        for row in spec.rows:
            if row is reference:
                continue
            pairs = [
                (run, baseline[run.seed])
                for run in cell_records(records, row, column, noise)
                if run.seed in baseline
                and run.trajectories == baseline[run.seed].trajectories
                and len(run.outcomes) == len(baseline[run.seed].outcomes)
            ]
            if pairs:
                lines.append(_paired_line(row, reference, column, pairs))
    return lines


def _paired_line(row: Row, reference: Row, column: Column, pairs) -> str:
    first = [o for run, _ in pairs for o in run.outcomes]
    second = [o for _, base in pairs for o in base.outcomes]
    margin = 100 * (np.mean(first) - np.mean(second))
    p = mcnemar_p(first, second)
    seeds = ", ".join(str(run.seed) for run, _ in pairs)
    return (f"- {column.label}: {row.label} minus {reference.label}: {margin:+.1f} points over "
            f"{len(first)} paired episodes (seeds {seeds}), exact McNemar p = {p:.2g}"
            + (" (significant at 0.05)" if p < 0.05 else ""))  # fmt: skip


def render_table(spec: TableSpec, records: list[Record], noise: float = 0.0) -> str:
    """The Markdown of one table for the runs on data of DART noise ``noise``."""
    protocol = "the thesis protocol" if noise == 0 else f"DART demonstrations (noise {noise:g})"
    lines = [
        f"## {spec.title}, {protocol}",
        "",
        "Each cell: mean +/- std of the success rate over seeds (n seeds), then all their test "
        "episodes pooled with the Wilson 95% interval; the thesis's figure on the row below. "
        f"`{MISSING}`: not run.",
        "",
        "| model | " + " | ".join(c.label for c in spec.columns) + " |",
        "|---|" + "---|" * len(spec.columns),
    ]
    for row in spec.rows:
        cells = [format_cell(cell_records(records, row, c, noise)) for c in spec.columns]
        lines.append(f"| {row.label} | " + " | ".join(cells) + " |")
        lines.append("| *thesis* | " + " | ".join(_thesis_cell(v) for v in row.thesis) + " |")
    paired = paired_lines(spec, records, noise)
    if paired:
        lines += ["", "Paired against the same test trajectories and seeds:", "", *paired]
    return "\n".join(lines) + "\n"


def noise_levels(records: list[Record]) -> list[float]:
    return sorted({r.expert_noise for r in records} | {0.0})


def write_report(
    paths: list[Path],
    out: Path,
    tables: list[str] | None = None,
    data_root: Path | None = None,
    log: Callable[[str], None] = print,
) -> list[Path]:
    """Render ``tables`` (default: all) from the results below ``paths`` into ``out``: one
    Markdown file per table and an index; returns the files written."""
    keys = tables or list(TABLES)
    unknown = [k for k in keys if k not in TABLES]
    if unknown:
        raise ValueError(f"unknown table {unknown[0]!r}; choose from {', '.join(TABLES)}")
    records, skipped = load_records(paths, data_root)
    if not records:
        raise ValueError(
            f"no evaluation results below {', '.join(map(str, paths))} (result.json files "
            "written by fit, reproduce, dagger or evaluate, with the run's config.yaml beside)"
        )
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for key in keys:
        text = "\n".join(render_table(TABLES[key], records, n) for n in noise_levels(records))
        path = out / f"table_{key.replace('.', '_')}.md"
        atomic_write_bytes(path, text.encode())
        written.append(path)
    index = _index(keys, records, skipped)
    atomic_write_bytes(out / "index.md", index.encode())
    written.append(out / "index.md")
    log(f"read {len(records)} results ({len(skipped)} skipped); wrote {len(written)} files "
        f"to {out}")  # fmt: skip
    return written


def _index(keys: list[str], records: list[Record], skipped: list[Path]) -> str:
    lines = ["# Results", "", f"Generated by `lit-attention report` from {len(records)} "
             "evaluations.", ""]  # fmt: skip
    lines += [f"- [{TABLES[k].title}](table_{k.replace('.', '_')}.md)" for k in keys]
    if skipped:
        lines += ["", "Not read (no run description or training dataset found):", ""]
        lines += [f"- `{path}`" for path in skipped]
    return "\n".join(lines) + "\n"
