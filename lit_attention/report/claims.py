"""The thesis's central claims, each decided from the records by one paired test.

A claim compares two cells (a row of a table in one column against another row, or the same
runs tested two ways) under a training protocol: the thesis's (behavioural cloning on its
demonstrations) and drift correction (warm-start DAgger from DART demonstrations). Its
verdict: *holds* (the claimed difference, significant at 0.05 by an exact McNemar test on the
paired episodes; for a claim of parity, no significant difference), *direction only* (the
claimed sign, not significant), *not reproduced* (the opposite sign, or a significant gap
against a claim of parity) or *not measured* (a cell without paired runs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lit_attention.report.cells import cell_records
from lit_attention.report.records import Record
from lit_attention.report.statistics import mcnemar_p
from lit_attention.report.table_spec import THESIS_PROTOCOL, Column, Protocol, Row
from lit_attention.report.thesis_tables import TABLES
from lit_attention.sim.textures import TEXTURES

SIGNIFICANCE = 0.05
DRIFT_CORRECTED: Protocol = ("dagger, warm start", 0.4, "fixed", 1, TEXTURES[0])
"""The drift-corrected protocol the claims are also decided under (warm-start DAgger from the
DART level the plan's DAgger groups start from)."""
KEYPOINT_TRACKS_PX = 8.0
"""A DSAE keypoint tracks the target when its closest keypoint is within 8 px on average: a
third of the 32x24 crop's width, so a crop centred on it still holds the target."""


@dataclass(frozen=True)
class Comparison:
    """Two cells, ``first`` claimed better than ``second`` (``parity``: claimed as good)."""

    table: str
    first: tuple[str, str]  # (row model or label, column label)
    second: tuple[str, str]
    parity: bool = False
    second_table: str | None = None  # the second cell's table, where another one holds it


@dataclass(frozen=True)
class Claim:
    text: str
    comparisons: tuple[Comparison, ...] = ()  # all must hold for the claim to (the weakest)
    figure: Callable[[list[Record], Protocol], str] | None = None  # a claim on a figure


def _cell(table: str, row_name: str, column: str) -> tuple[Row, Column]:
    """A table's cell by its row's model (or label, where rows share a model) and column."""
    spec = TABLES[table]
    row = next(r for r in spec.rows if row_name in (r.label, r.model))
    return row, next(c for c in spec.columns if c.label == column)


def _paired(records: list[Record], comparison: Comparison, protocol: Protocol):
    """The paired outcomes of the two cells (same seeds, same test starts), or ``None``."""
    first = cell_records(records, *_cell(comparison.table, *comparison.first), protocol)
    other = comparison.second_table or comparison.table
    second = {r.seed: r for r in cell_records(records, *_cell(other, *comparison.second),
                                              protocol)}  # fmt: skip
    pairs = [
        (run, second[run.seed])
        for run in first
        if run.seed in second
        and run.trajectories.split("|")[:3] == second[run.seed].trajectories.split("|")[:3]
        and len(run.outcomes) == len(second[run.seed].outcomes)
    ]
    if not pairs:
        return None
    return ([o for a, _ in pairs for o in a.outcomes], [o for _, b in pairs for o in b.outcomes],
            sorted(a.seed for a, _ in pairs))  # fmt: skip


def decide(records: list[Record], comparison: Comparison, protocol: Protocol) -> tuple[str, str]:
    """A comparison's verdict and the line that says what decided it."""
    paired = _paired(records, comparison, protocol)
    if paired is None:
        return "not measured", "no paired runs of both cells"
    first, second, seeds = paired
    margin = 100 * (np.mean(first) - np.mean(second))
    p = mcnemar_p(first, second)
    if comparison.parity:
        verdict = "holds" if p >= SIGNIFICANCE or margin > 0 else "not reproduced"
    elif margin > 0:
        verdict = "holds" if p < SIGNIFICANCE else "direction only"
    else:
        verdict = "not reproduced"
    test = (f"{margin:+.1f} points over {len(first)} paired episodes (seeds "
            f"{', '.join(map(str, seeds))}), exact McNemar p = {p:.2g}")  # fmt: skip
    return verdict, test


def _keypoint_distance(records: list[Record], protocol: Protocol) -> tuple[str, str]:
    """Whether the best-weighted DSAE's closest keypoint is within
    :data:`KEYPOINT_TRACKS_PX` of the target (table 6.1's 80% column)."""
    spec = TABLES["6.1"]
    column = spec.columns[0]
    best = None
    for row in spec.rows:
        runs = cell_records(records, row, column, protocol, spec.metric)
        if runs:
            mean = float(np.mean([r.figures[spec.metric] for r in runs]))
            best = min(best or (mean, row.label, len(runs)), (mean, row.label, len(runs)))
    if best is None:
        return "not measured", "no DSAE run of table 6.1"
    mean, label, seeds = best
    verdict = "holds" if mean <= KEYPOINT_TRACKS_PX else "not reproduced"
    return verdict, (f"{label}: the closest keypoint {mean:.2f} px from the target ({seeds} "
                     f"seeds; tracking: within {KEYPOINT_TRACKS_PX:g} px)")  # fmt: skip


S1 = "Scene 1"
GUIDED_RETRAINED = "MetaSTN + DSAE + guided init, scale 0.5, linearised, retrained (b)"
CLAIMS = (
    Claim("Hard attention beats the full image (table 9.1, Scene 1: CoordConv 32x24 against "
          "the full image)",
          (Comparison("9.1", ("attention_coord_32x24", S1), ("full_128x96", S1)),)),
    Claim("Attention needs less data (table 5.1, 20% of the data: CoordConv 32x24 against the "
          "full image)",
          (Comparison("5.1", ("attention_coord_32x24", "20%"), ("full_128x96", "20%")),)),
    Claim("CoordConv is the best encoding (table 5.1, 80%: Coord against V1, V2 and Tile, "
          "32x24)",
          tuple(Comparison("5.1", ("attention_coord_32x24", "80%"), (f"attention_{e}_32x24", "80%"))
                for e in ("v1", "v2", "tile"))),
    Claim("DSAE keypoints track the target (table 6.1)", figure=_keypoint_distance),
    Claim("The keypoint controller matches attention (table 9.1, Scene 1: against CoordConv "
          "32x24)",
          (Comparison("9.1", ("keypoint_controller", S1), ("attention_coord_32x24", S1),
                      parity=True),)),
    Claim("Soft Context beats Soft Mask (table 7.1)",
          (Comparison("7.1", ("soft_context", S1), ("soft_mask", S1)),)),
    Claim("MetaSTN R matches the 64x48 crop (table 8.1's guided scale 0.5, retrained, against "
          "table 9.1's CoordConv 64x48, Scene 1)",
          (Comparison("8.1", (GUIDED_RETRAINED, S1), ("attention_coord_64x48", S1),
                      parity=True, second_table="9.1"),)),
    Claim("Keypoints are fragile to unseen distractors (the keypoint controller of table 9.1 "
          "tested without random distractors, against the same runs with them, table 9.2)",
          (Comparison("9.1", ("keypoint_controller", S1), ("keypoint_controller", S1),
                      second_table="9.2"),)),
    Claim("The RL cropping agent does not track the target (chapter 8)"),
)  # fmt: skip


VERDICTS = ("not measured", "not reproduced", "direction only", "holds")  # weakest first


def _verdict(claim: Claim, records: list[Record], protocol: Protocol) -> tuple[str, str]:
    """The claim's verdict (the weakest of its comparisons') and what decided it."""
    if claim.comparisons:
        decided = [decide(records, c, protocol) for c in claim.comparisons]
        verdict = min((v for v, _ in decided), key=VERDICTS.index)
        against = [c.second[0] for c in claim.comparisons]
        tests = [f"against {a}: {t}" if len(against) > 1 else t
                 for a, (_, t) in zip(against, decided, strict=True)]  # fmt: skip
        return verdict, "; ".join(tests)
    if claim.figure is not None:
        return claim.figure(records, protocol)
    return "not measured", "`rl-crop` writes no record the reports read"


def render_claims(records: list[Record]) -> str:
    """The claims page: each claim's verdict under the thesis's protocol and under drift
    correction, with the test that decides it."""
    lines = [
        "# The thesis's central claims, decided from the records",
        "",
        "Verdicts: *holds* (the claimed difference, significant at 0.05 by an exact McNemar "
        "test on paired episodes; for a claim of parity, no significant gap), *direction "
        "only* (the claimed sign, not significant), *not reproduced* (the opposite sign, or a "
        "significant gap against parity), *not measured* (no paired runs). Drift correction: "
        "warm-start DAgger from DART 0.4 demonstrations.",
        "",
        "| claim | thesis protocol | test | drift correction | test |",
        "|---|---|---|---|---|",
    ]
    for claim in CLAIMS:
        thesis = _verdict(claim, records, THESIS_PROTOCOL)
        drift = _verdict(claim, records, DRIFT_CORRECTED)
        lines.append(f"| {claim.text} | {thesis[0]} | {thesis[1]} | {drift[0]} | {drift[1]} |")
    return "\n".join(lines) + "\n"
