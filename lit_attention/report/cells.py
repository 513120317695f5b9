"""Which runs fill a table's cell, and the paired tests between cells: a row against the
table's reference row on the same test trajectories and seeds, and a row's runs against the
same runs tested the other way (chapter 9: with random distractors injected, or without)."""

from __future__ import annotations

import numpy as np

from lit_attention.report.records import MISSING as NO_ARGUMENT
from lit_attention.report.records import Record
from lit_attention.report.statistics import mcnemar_p
from lit_attention.report.table_spec import (
    GIVEN,
    ROLLOUT_SELECTED,
    Column,
    Protocol,
    Row,
    TableSpec,
)


def _measures(record: Record, metric: str | None) -> bool:
    """Whether a run has the table's figure: a validation figure, or test episodes."""
    return metric in record.figures if metric else bool(record.outcomes)


def _of_row(record: Record, row: Row) -> bool:
    """Whether the run is of the row's model: its config's name, or its class for a row that
    names one (a DSAE run is one whatever it was called)."""
    if row.model_class is not None:  # and kept on the same figure as the row's runs
        rollouts = row.model.endswith(ROLLOUT_SELECTED)
        return (
            record.model_class == row.model_class
            and record.model.endswith(ROLLOUT_SELECTED) == rollouts
        )
    return record.model == row.model


def _given(record: Record, row: Row) -> bool:
    """Whether the run's model was configured with the row's arguments (``GIVEN``: any value
    but ``None``)."""
    return all(
        record.hyperparameter(name) not in (None, NO_ARGUMENT)
        if value is GIVEN
        else record.hyperparameter(name) == value
        for name, value in row.where
    )


def cell_records(
    records: list[Record], row: Row, column: Column, protocol: Protocol, metric: str | None = None
) -> list[Record]:
    """The runs of one cell, one per seed (the first file of a seed: ``result.json`` before
    ``result_none.json`` when both tested the same way); a smoke run (``Record.reduced``)
    fills none."""
    chosen: dict[int | None, Record] = {}
    for record in records:
        if (
            not record.reduced
            and _of_row(record, row)
            and _measures(record, metric)
            and _given(record, row)
            and record.scene == column.scene
            and record.train_distractors == column.training_distractors
            and record.test_distractors == column.test_distractors
            and abs(record.train_fraction - column.train_fraction) < 1e-9
            and record.training_protocol == protocol
        ):
            chosen.setdefault(record.seed, record)
    return [chosen[seed] for seed in sorted(chosen, key=lambda s: (s is None, s))]


def paired_lines(spec: TableSpec, records: list[Record], protocol: Protocol) -> list[str]:
    """One line per row and column evaluated on the reference row's trajectories and seeds."""
    if spec.reference is None or spec.metric:
        return []
    reference = next(row for row in spec.rows if row.model == spec.reference)
    lines = []
    for column in spec.columns:
        baseline = {r.seed: r for r in cell_records(records, reference, column, protocol)}
        for row in spec.rows:
            if row is reference:
                continue
            pairs = [
                (run, baseline[run.seed])
                for run in cell_records(records, row, column, protocol)
                if run.seed in baseline
                and run.trajectories == baseline[run.seed].trajectories
                and len(run.outcomes) == len(baseline[run.seed].outcomes)
            ]
            if pairs:
                lines.append(_paired_line(row, column, pairs, reference.label))
    return lines


def _paired_line(row: Row, column: Column, pairs, against: str) -> str:
    first = [o for run, _ in pairs for o in run.outcomes]
    second = [o for _, base in pairs for o in base.outcomes]
    margin = 100 * (np.mean(first) - np.mean(second))
    p = mcnemar_p(first, second)
    seeds = ", ".join(str(run.seed) for run, _ in pairs)
    return (f"- {column.label}: {row.label} minus {against}: {margin:+.1f} points over "
            f"{len(first)} paired episodes (seeds {seeds}), exact McNemar p = {p:.2g}"
            + (" (significant at 0.05)" if p < 0.05 else ""))  # fmt: skip


def retest_lines(
    spec: TableSpec, retested: TableSpec | None, records: list[Record], protocol: Protocol
) -> list[str]:
    """One line per row and column whose runs ``retested`` also holds, tested the other way
    from the same starts: each run paired with itself (its run folder's other result)."""
    if retested is None:
        return []
    lines, against = [], f"its runs in table {retested.key}"
    for column, other in zip(spec.columns, retested.columns, strict=True):
        for row in spec.rows:
            before = {r.path.parent: r for r in cell_records(records, row, other, protocol)}
            pairs = [
                (run, before[run.path.parent])
                for run in cell_records(records, row, column, protocol)
                if run.path.parent in before and _same_starts(run, before[run.path.parent])
            ]
            if pairs:
                lines.append(_paired_line(row, column, pairs, against))
    return lines


def _same_starts(first: Record, second: Record) -> bool:
    """Whether two tests rolled out from the same starts (whatever their distractors)."""
    starts = first.trajectories.split("|")[:3] == second.trajectories.split("|")[:3]
    return starts and len(first.outcomes) == len(second.outcomes)
