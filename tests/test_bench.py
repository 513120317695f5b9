"""The benchmarks' verdicts: a missed budget exits 1, a missing dataset one error line and 2
(the budgets themselves are measured by running ``bench/``, never in tests)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.tiny import ROOT

sys.path.insert(0, str(ROOT / "bench"))
import budgets  # noqa: E402  (bench/ is a folder of scripts, not a package)


def test_a_missed_budget_exits_non_zero_and_says_which(capsys):
    assert budgets.check("fast path / bare loop", 0.9, 0.85)
    assert not budgets.check("slow path / bare loop", 0.5, 0.85)
    assert budgets.exit_code([True, False]) == budgets.MISSED_EXIT == 1
    assert budgets.exit_code([True, True]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[:2] == [
        "ok     fast path / bare loop: 0.90 (budget >= 0.85)",
        "MISSED slow path / bare loop: 0.50 (budget >= 0.85)",
    ]
    assert "1 of 2 budgets missed" in out


@pytest.mark.parametrize("script", ["rollout.py", "train.py"])
def test_a_benchmark_without_its_dataset_is_one_error_line(script, tmp_path):
    missing = tmp_path / "nowhere"
    result = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), "--data", str(missing)],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == budgets.NO_DATA_EXIT == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"error: no dataset at {missing}; create it with: lit-attention")


@pytest.mark.parametrize(
    ("features", "tier"),
    [(("amx_bf16", "avx512_bf16"), "amx"), (("avx512_bf16",), "avx512_bf16"),
     ((), "no native bf16")],
)  # fmt: skip
def test_the_training_budgets_follow_what_the_cpu_computes_bf16_with(features, tier, monkeypatch):
    import lit_attention.common.precision as precision

    monkeypatch.setattr(precision, "native_bf16_features", lambda: features)
    assert budgets.cpu_tier() == tier
    for family in budgets.TRAIN_SPEEDUP.values():
        assert set(family) == {budgets.AMX, budgets.AVX512_BF16, budgets.NO_NATIVE_BF16}
        assert family[budgets.AMX] >= family[budgets.AVX512_BF16] >= family[budgets.NO_NATIVE_BF16]
