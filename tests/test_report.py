"""The statistics of result tables: Wilson intervals, the exact McNemar test, pooled cells."""

from __future__ import annotations

import math

import pytest

from lit_attention.report.statistics import aggregate, markdown_table, mcnemar_p, wilson_interval


def test_wilson_intervals_match_known_values_and_stay_in_range():
    assert wilson_interval(50, 100) == pytest.approx((0.4038, 0.5962), abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    low, high = wilson_interval(100, 100)
    assert high == pytest.approx(1.0) and low == pytest.approx(0.9630, abs=1e-4)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_the_exact_mcnemar_test_counts_only_discordant_pairs():
    first = [True] * 10 + [False] * 5 + [True] * 40  # 10 only-first, 5 only-second, 40 both
    second = [False] * 10 + [True] * 5 + [True] * 40
    assert mcnemar_p(first, second) == pytest.approx(
        2 * sum(math.comb(15, k) for k in range(6)) / 2**15
    )
    assert mcnemar_p(first, first) == 1.0
    assert mcnemar_p([True] * 12, [False] * 12) == pytest.approx(2 / 2**12)
    with pytest.raises(ValueError, match="paired outcomes differ in number: 2 and 1"):
        mcnemar_p([True, False], [True])


def test_a_row_pools_every_runs_episodes_with_its_interval():
    def run(wins: int) -> dict:
        episodes = [{"success": i < wins} for i in range(10)]
        return {"success_rate": wins / 10, "mean_final_distance": 0.02, "episodes": episodes}

    row = aggregate("coord", [run(8), run(6)])
    assert row["pooled_success"]["successes"] == 14 and row["pooled_success"]["episodes"] == 20
    low, high = (v / 100 for v in row["pooled_success"]["interval_pct"])
    assert (low, high) == pytest.approx(wilson_interval(14, 20))
    assert f"| 14/20 [{100 * low:.1f}, {100 * high:.1f}] |" in markdown_table([row])


def test_every_command_states_a_test_with_its_interval():
    from lit_attention.report.summaries import test_line

    line = test_line({"success_rate": 0.5, "episodes_count": 100, "mean_final_distance": 0.0123},
                     "best.ckpt", "out/result.json")  # fmt: skip
    low, high = wilson_interval(50, 100)
    assert line == (
        f"success rate 0.500 [{low:.3f}, {high:.3f}] over 100 test episodes, checkpoint "
        "best.ckpt; mean final distance 1.23 cm; wrote out/result.json"
    )
