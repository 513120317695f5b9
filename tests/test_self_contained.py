"""Self-contained checkpoints: a policy on a frozen part (a DSAE, a MetaSTN) is evaluated from
its own checkpoint after the part's file is gone."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from lit_attention.checkpoints import read_checkpoint
from lit_attention.cli import main
from lit_attention.evaluation import evaluate_checkpoint
from tests.tiny import tiny_config

ROOT = Path(__file__).resolve().parents[1]
CASES = {  # config: (the option naming the frozen part, the fixture holding it)
    "keypoint_controller": ("--model.dsae_checkpoint", "tiny_dsae"),
    "heuristic_32x24": ("--model.dsae_checkpoint", "tiny_dsae"),
    "meta_stn_retrained": ("--model.stn_checkpoint", "tiny_stn"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_a_policy_is_evaluated_after_its_frozen_part_is_deleted(
    name, request, tiny_dataset, tmp_path
):
    option, fixture = CASES[name]
    part = tmp_path / "part" / "frozen.ckpt"
    part.parent.mkdir()
    shutil.copy(request.getfixturevalue(fixture), part)
    args = tiny_config(ROOT / "configs" / f"{name}.yaml", tiny_dataset, tmp_path, 1000)
    assert main(["fit", *args, option, str(part), "--trainer.max_epochs", "1"]) == 0
    (best,) = (tmp_path / "runs").glob("*/*/checkpoints/best-*.ckpt")
    shutil.rmtree(part.parent)  # the DSAE's (or the MetaSTN's) run is gone
    summary = evaluate_checkpoint(best, out=tmp_path / "result.json", trajectories=1)
    assert 0.0 <= summary["success_rate"] <= 1.0
    hparams = read_checkpoint(best)["hyper_parameters"]
    assert hparams.get("dsae") or hparams.get("stn")  # what rebuilt it instead of the file
