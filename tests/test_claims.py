"""The claims page: each claim decided by its paired test, from synthetic records."""

from __future__ import annotations

from pathlib import Path

from lit_attention.report.claims import CLAIMS, Comparison, decide, render_claims
from lit_attention.report.records import Record
from lit_attention.report.table_spec import THESIS_PROTOCOL


def _run(model: str, wins: int, seed: int = 0, test: str = "scene") -> Record:
    outcomes = (True,) * wins + (False,) * (100 - wins)
    return Record(
        path=Path(f"{model}/{seed}/{test}.json"), model=model, seed=seed, scene="scene1",
        train_distractors="scene", test_distractors=test, train_fraction=0.8, expert_noise=0.0,
        target_placement="fixed", protocol="bc", trajectories=f"scene1|starts|None|{test}",
        outcomes=outcomes,
    )  # fmt: skip


ATTENTION = Comparison("9.1", ("attention_coord_32x24", "Scene 1"), ("full_128x96", "Scene 1"))


def test_a_significant_margin_holds_a_small_one_is_direction_only_a_reversed_one_fails():
    def verdict(crop: int, full: int) -> str:
        records = [_run("attention_coord_32x24", crop), _run("full_128x96", full)]
        return decide(records, ATTENTION, THESIS_PROTOCOL)[0]

    assert verdict(80, 40) == "holds"
    assert verdict(52, 50) == "direction only"
    assert verdict(40, 80) == "not reproduced"
    assert decide([_run("full_128x96", 50)], ATTENTION, THESIS_PROTOCOL) == (
        "not measured", "no paired runs of both cells",
    )  # fmt: skip
    test = decide([_run("attention_coord_32x24", 80), _run("full_128x96", 40)], ATTENTION,
                  THESIS_PROTOCOL)[1]  # fmt: skip
    assert test.startswith("+40.0 points over 100 paired episodes (seeds 0), exact McNemar p = ")


def test_parity_holds_without_a_significant_gap_and_fails_with_one():
    parity = Comparison("9.1", ("keypoint_controller", "Scene 1"),
                        ("attention_coord_32x24", "Scene 1"), parity=True)  # fmt: skip
    close = [_run("keypoint_controller", 48), _run("attention_coord_32x24", 52)]
    assert decide(close, parity, THESIS_PROTOCOL)[0] == "holds"
    far = [_run("keypoint_controller", 10), _run("attention_coord_32x24", 80)]
    assert decide(far, parity, THESIS_PROTOCOL)[0] == "not reproduced"


def test_the_page_has_every_claim_under_both_protocols():
    page = render_claims([_run("attention_coord_32x24", 80), _run("full_128x96", 40)])
    rows = [line for line in page.splitlines() if line.startswith("| ") and "---" not in line]
    assert len(rows) == 1 + len(CLAIMS)  # the header, then one a claim
    assert " | holds | +40.0 points over 100 paired episodes" in rows[1]
    assert rows[1].endswith("| not measured | no paired runs of both cells |")  # no DAgger runs
    assert "fragile to unseen distractors" in page and "RL cropping agent" in page


def test_a_smoke_run_fills_no_cell():
    from dataclasses import replace

    from lit_attention.report.cells import cell_records
    from lit_attention.report.thesis_tables import TABLES

    spec = TABLES["9.1"]
    row = next(r for r in spec.rows if r.model == "full_128x96")
    run = _run("full_128x96", 50)
    assert cell_records([run], row, spec.columns[0], THESIS_PROTOCOL) == [run]
    for smoke in (replace(run, demos=10), replace(run, max_epochs=1)):
        assert smoke.reduced and cell_records([smoke], row, spec.columns[0], THESIS_PROTOCOL) == []
    assert not replace(run, demos=150, max_epochs=250).reduced
