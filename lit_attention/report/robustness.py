"""The robustness suite's table and heatmap: per checkpoint (a run) and perturbation cell, the
success rate with its Wilson 95% interval, the drop from the same run unperturbed with the
exact McNemar test of the paired episodes, and the grounding (the share of steps on target,
and the success of the episodes that kept against those that lost the target)."""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np

from lit_attention.report.statistics import mcnemar_p, outcomes, wilson_interval

UNPERTURBED = "unperturbed"
SIGNIFICANT = 0.05  # a drop marked on the heatmap: exact McNemar p below 5%

Measured = tuple[str, str, int, dict]
"""(run, factor, strength, result): a cell's ``result.json`` payload as ``robustness`` wrote
it (or a record's outcomes and grounding as ``{"episodes": [...], "grounding": ...}``)."""


def robustness_rows(measured: Sequence[Measured]) -> list[dict]:
    """One row per cell, each perturbed cell paired with its run's unperturbed one."""
    base = {run: outcomes([r]) for run, factor, _, r in measured if factor == UNPERTURBED}
    rows = []
    for run, factor, strength, result in measured:
        paired, reference = outcomes([result]), base.get(run)
        described = (result.get("perturbation") or {}).get("description", "")
        row = {"run": run, "factor": factor, "strength": strength,
               "successes": sum(paired), "episodes": len(paired),
               "grounding": result.get("grounding"), "description": described}  # fmt: skip
        if factor != UNPERTURBED and reference is not None and len(reference) == len(paired):
            row["drop_points"] = 100.0 * (sum(reference) - sum(paired)) / len(paired)
            row["p"] = mcnemar_p(reference, paired)
        rows.append(row)
    return rows


def _rate(row: dict) -> str:
    low, high = wilson_interval(row["successes"], row["episodes"])
    rate = 100.0 * row["successes"] / row["episodes"]
    return f"{rate:.1f} [{100 * low:.1f}, {100 * high:.1f}]"


def _grounding(row: dict) -> tuple[str, str]:
    grounding = row["grounding"]
    if not grounding:
        return "-", "-"
    share = f"{100 * grounding['on_target_share']:.0f}% ({grounding['kind']})"
    kept, lost = grounding["kept_target"], grounding["lost_target"]
    split = " / ".join(
        f"{100 * g['successes'] / g['episodes']:.0f}% of {g['episodes']}" if g["episodes"] else "-"
        for g in (kept, lost)
    )
    return share, split


def robustness_table(rows: Sequence[dict]) -> str:
    """The rows as Markdown: one block per run, its unperturbed cell first."""
    lines = [
        "| run | factor | strength | success % [Wilson 95%] | drop (points) | McNemar p "
        "| on target | success kept / lost target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in sorted(rows, key=lambda r: (r["run"], r["factor"] != UNPERTURBED, r["factor"],
                                           r["strength"])):  # fmt: skip
        drop = f"{row['drop_points']:+.1f}" if "drop_points" in row else "-"
        p = f"{row['p']:.3g}" if "p" in row else "-"
        share, split = _grounding(row)
        strength = row["strength"] or "-"
        lines.append(f"| {row['run']} | {row['factor']} | {strength} | {_rate(row)} | {drop} "
                     f"| {p} | {share} | {split} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def heatmap_png(rows: Sequence[dict]) -> bytes:
    """Runs x (factor, strength): the drop in points from unperturbed, red where the run
    lost, each cell's figure written in it, ``*`` where McNemar's p < :data:`SIGNIFICANT`."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    perturbed = [r for r in rows if "drop_points" in r]
    runs = sorted({r["run"] for r in perturbed}) or ["(none)"]
    columns = sorted({(r["factor"], r["strength"]) for r in perturbed})
    grid = np.full((len(runs), max(len(columns), 1)), np.nan)
    marks: dict[tuple[int, int], str] = {}
    for row in perturbed:
        i, j = runs.index(row["run"]), columns.index((row["factor"], row["strength"]))
        grid[i, j] = row["drop_points"]
        marks[i, j] = f"{row['drop_points']:.0f}" + ("*" if row["p"] < SIGNIFICANT else "")
    figure = Figure(figsize=(max(6.0, 0.42 * len(columns) + 3), 1.0 + 0.5 * len(runs)))
    axes = figure.add_subplot()
    image = axes.imshow(grid, cmap="RdBu_r", vmin=-100, vmax=100, aspect="auto")
    for (i, j), text in marks.items():
        axes.text(j, i, text, ha="center", va="center", fontsize=6)
    axes.set_yticks(range(len(runs)), runs, fontsize=6)
    axes.set_xticks(range(len(columns)), [f"{f} {s}" for f, s in columns], rotation=90,
                    fontsize=6)  # fmt: skip
    figure.colorbar(image, ax=axes, label="drop from unperturbed (points)")
    axes.set_title("success lost under each perturbation (* McNemar p < 0.05)", fontsize=8)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=150)
    return buffer.getvalue()


ROBUSTNESS_PAGE = "robustness.md"
ROBUSTNESS_FIGURE = "robustness.png"


def records_measured(records: Sequence) -> list[Measured]:
    """The robustness cells among ``records``: every record in a folder that holds a
    perturbed one (``robustness`` writes a checkpoint's cells into one folder)."""
    folders = {r.path.parent for r in records if r.perturbation}
    measured = []
    for record in records:
        if record.path.parent not in folders:
            continue
        factor, _, strength = (record.perturbation or f"{UNPERTURBED} 0").rpartition(" ")
        result = {"episodes": [{"success": o} for o in record.outcomes],
                  "grounding": record.grounding}  # fmt: skip
        measured.append((record.path.parent.name, factor, int(strength), result))  # the RUN
    return measured


def render_robustness(records: Sequence) -> tuple[str, bytes | None]:
    """``docs/results/robustness.md`` and its heatmap from the records (none: a page saying
    how to measure them)."""
    rows = robustness_rows(records_measured(records))
    heading = "## Robustness: each run under every perturbation factor and strength\n\n"
    if not rows:
        return heading + "No robustness records yet: run `lit-attention robustness --ckpt ... " \
            "--out DIR`, then `lit-attention report DIR ...`.\n", None  # fmt: skip
    note = (
        "Each run's test trajectories unperturbed and under each factor (the same start "
        "offsets), the drop in points from unperturbed with the exact McNemar test of the "
        "paired episodes; *on target*: the mean share of an episode's steps where the policy "
        "looked at the target (its window, attention map, keypoints or input-gradient "
        "saliency against the target's mask); then the success of the episodes that kept "
        f"the target and of those that lost it.\n\n![heatmap]({ROBUSTNESS_FIGURE})\n\n"
    )
    return heading + note + robustness_table(rows), heatmap_png(rows)
