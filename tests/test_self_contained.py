"""Self-contained checkpoints: a policy on frozen parts (a DSAE, a MetaSTN, an RL agent) is
evaluated from its own checkpoint after the parts' files are gone."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from lit_attention.cli import main
from lit_attention.common.checkpoints import read_checkpoint
from lit_attention.runs.evaluation import evaluate_checkpoint
from tests.tiny import tiny_config

ROOT = Path(__file__).resolve().parents[1]
CASES = {  # config: {the option naming a frozen part: the fixture holding it}, more options
    "keypoint_controller": ({"--model.dsae_checkpoint": "tiny_dsae"}, []),
    "heuristic_32x24": ({"--model.dsae_checkpoint": "tiny_dsae"}, []),
    "meta_stn_retrained": ({"--model.stn_checkpoint": "tiny_stn"}, []),
    "agent_crop_32x24": (
        {"--model.agent": "tiny_agent", "--model.dsae_checkpoint": "tiny_dsae"},
        ["--model.algo", "ppo"],
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_a_policy_is_evaluated_after_its_frozen_part_is_deleted(
    name, request, tiny_dataset, tmp_path
):
    parts, options = CASES[name]
    folder = tmp_path / "parts"
    folder.mkdir()
    for option, fixture in parts.items():
        source = request.getfixturevalue(fixture)
        part = folder / f"{fixture}{source.suffix}"
        shutil.copy(source, part)
        options = [*options, option, str(part)]
    args = tiny_config(ROOT / "configs" / f"{name}.yaml", tiny_dataset, tmp_path, 1000)
    assert main(["fit", *args, *options, "--trainer.max_epochs", "1"]) == 0
    (best,) = (tmp_path / "runs").glob("*/*/checkpoints/best-*.ckpt")
    with_parts = json.loads((best.parents[1] / "result.json").read_text())["episodes"][0]
    shutil.rmtree(folder)  # the DSAE's, the MetaSTN's, the agent's files are gone
    summary = evaluate_checkpoint(best, out=tmp_path / "result.json", trajectories=1)
    # the same policy: test trajectory 0 ends where it ended while the parts' files existed
    (without_parts,) = summary["episodes"]
    assert without_parts["final_distance"] == pytest.approx(with_parts["final_distance"], abs=1e-6)
    hparams = read_checkpoint(best)["hyper_parameters"]
    recorded = {"dsae_checkpoint": "dsae", "stn_checkpoint": "stn", "agent": "agent_network"}
    for option in parts:  # what rebuilt each part instead of its file
        assert hparams[recorded[option.removeprefix("--model.")]]
