"""Table 9.6 of ``lit-attention report``: each model's parameters, training time and
inference time as measured here, beside the thesis's."""

from __future__ import annotations

import numpy as np

from lit_attention.report.records import Record
from lit_attention.report.table_spec import ROLLOUT_SELECTED
from lit_attention.report.thesis_tables import COSTS

MISSING = "-"  # as in the other tables


def render_costs(records: list[Record]) -> str:
    """Table 9.6: per model, its parameters, training time and inference time as measured
    here (the mean over its runs that recorded them) beside the thesis's."""
    lines = [
        "## Table 9.6: training time, inference time and parameters",
        "",
        "Measured here on this machine's CPU: training minutes until the kept checkpoint (its "
        "fit clock; a keypoint controller's or MetaSTN's excludes its DSAE), "
        "milliseconds of one `act` on a stored frame, parameters (frozen parts included); the "
        "mean over the runs that recorded them (n). The thesis: a GTX 1080. `-`: not measured.",
        "",
        "| model | runs | training (min) | inference (ms) | parameters | thesis: training (min) "
        "| thesis: inference (ms) | thesis: parameters |",
        "|---|---|---|---|---|---|---|---|",
    ]
    models = sorted({r.model for r in records} | set(COSTS))
    for model in models:
        first: dict[tuple, Record] = {}  # one per run: its first record, as the other tables
        for r in records:
            if r.model == model and r.perturbation is None:  # a robustness cell is no run
                first.setdefault((r.path.parent, r.seed, r.training_protocol), r)
        runs = list(first.values())
        label, *thesis = COSTS.get(model, (_label(model), None, None, None))
        lines.append(
            f"| {label} | {len(runs)} | {_mean((r.training_seconds for r in runs), 1 / 60, 1)} | "
            f"{_mean((r.inference_ms for r in runs), 1, 2)} | "
            f"{_mean((r.parameters for r in runs), 1, 0)} | "
            + " | ".join(MISSING if v is None else str(v) for v in thesis)
            + " |"
        )
    return "\n".join(lines) + "\n"


def _label(model: str) -> str:
    """A model's label: a closed-loop selection row is named after its model's."""
    base = model.removesuffix(ROLLOUT_SELECTED)
    if base != model and base in COSTS:
        return f"{COSTS[base][0]}, kept on validation rollouts"
    return model


def _mean(values, scale: float, digits: int) -> str:
    known = [v * scale for v in values if v is not None]
    return f"{np.mean(known):,.{digits}f}" if known else MISSING
