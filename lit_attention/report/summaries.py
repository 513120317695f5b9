"""What the run commands print and write about their own results: a test's one line (after
`fit`, `evaluate`, each grid cell and DAgger's last round), a DSAE's figures, DAgger's rounds
and a sweep's trials. Written here once, beside the tables ``report`` renders, so every
command states a result the same way."""

from __future__ import annotations

from lit_attention.report.statistics import wilson_interval


def test_line(summary: dict, checkpoint: object | None = None, wrote: object | None = None) -> str:
    """A test's result in one line: the success rate with its Wilson 95% interval, the
    episodes, the mean final distance, and optionally the checkpoint and the file written."""
    episodes = summary["episodes_count"]
    low, high = wilson_interval(round(summary["success_rate"] * episodes), episodes)
    where = f", checkpoint {checkpoint}" if checkpoint is not None else ""
    return (
        f"success rate {summary['success_rate']:.3f} [{low:.3f}, {high:.3f}] over {episodes} "
        f"test episodes{where}; mean final distance {summary['mean_final_distance'] * 100:.2f} cm"
        + (f"; wrote {wrote}" if wrote is not None else "")
    )


def grounding_line(grounding: dict) -> str:
    """An evaluation's grounding (``eval.grounding.grounding_summary``) in one line."""
    kept, lost = grounding["kept_target"], grounding["lost_target"]

    def rate(group: dict) -> str:
        share = group["successes"] / group["episodes"] if group["episodes"] else float("nan")
        return f"{share:.2f} of {group['episodes']}"

    return (
        f"grounding ({grounding['kind']}): on target at {grounding['on_target_share']:.2f} of "
        f"the steps; success {rate(kept)} episodes that kept the target, {rate(lost)} that "
        "lost it"
    )


def figures_line(summary: dict, wrote: object | None = None) -> str:
    """A run without a closed-loop test (a DSAE) in one line: its best checkpoint and the
    validation figures it recorded (``summary``: ``runs.evaluation.checkpoint_result``'s)."""
    figures = summary["figures"]
    text = ", ".join(f"{name} {value:.4g}" for name, value in figures.items()) or "no figures"
    return f"best checkpoint {summary['checkpoint']}; {text}" + (
        f"; wrote {wrote}" if wrote is not None else ""
    )


def dagger_round_line(row: dict) -> str:
    """One DAgger round as its log prints it."""
    return (
        f"round {row['round']}: {row['expert_labels']} expert-labelled frames "
        f"({row['training_frames']} in training, {row['added_demos']} added demonstrations), "
        f"validation episodes {row['val_success_rate']:.2f} "
        f"({row['val_final_distance'] * 100:.1f} cm), val/loss {row['val_loss']:.5f}, "
        f"{row['epochs']} epochs, best {row['checkpoint']}"
    )


def dagger_rounds_table(rounds: list[dict]) -> str:
    """DAgger's rounds as a Markdown table (``rounds.md`` beside ``rounds.json``)."""
    lines = [
        "| round | expert labels | training frames | added demos | validation success "
        "| validation distance (cm) | val/loss | epochs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rounds:
        lines.append(
            f"| {row['round']} | {row['expert_labels']} | {row['training_frames']} | "
            f"{row['added_demos']} | {row['val_success_rate']:.2f} | "
            f"{row['val_final_distance'] * 100:.1f} | {row['val_loss']:.5f} | {row['epochs']} |"
        )
    return "\n".join(lines) + "\n"


def sweep_table(summary: dict) -> str:
    """A sweep's trials as a Markdown table, with its best trial below (``results.md``)."""
    lines = [
        "| trial | state | parameters | val/loss | epochs | seconds |",
        "|---|---|---|---|---|---|",
    ]
    for row in summary["trials"]:
        window = row["window"]
        params = f"{window[0]}x{window[1]}" if window else row["params"]
        value = "-" if row["value"] is None else f"{row['value']:.5f}"
        lines.append(f"| {row['number']} | {row['state']} | {params} | {value} | "
                     f"{_or_dash(row['epochs'])} | {_or_dash(row['seconds'])} |")  # fmt: skip
    best = f"best: trial {summary['best_trial']}, val/loss {summary['best_value']:.5f}"
    if "best_success_rate" in summary:
        best += f", closed-loop success {summary['best_success_rate']:.3f} (best_result.json)"
    return "\n".join(lines) + f"\n\n{best}\n"


def _or_dash(value: object | None) -> str:
    return "-" if value is None else str(value)
