"""Disc insertion as a task kind: generated, cached, trained and evaluated like reaching."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from lit_attention.cli import main
from lit_attention.data.cache import open_dataset
from lit_attention.data.config import GenerationConfig
from lit_attention.data.generate import generate_dataset
from lit_attention.eval import episodes
from lit_attention.eval.rollout import evaluate_policy
from lit_attention.sim.task import DISC_INSERTION, REACHING, Task
from tests.tiny import ROOT, tiny_config, tiny_override

TINY_DISC = GenerationConfig(
    task_kind=DISC_INSERTION, distractors="random", demos=8, test_trajectories=3,
    width=64, height=48,
)  # fmt: skip


@pytest.fixture(scope="module")
def tiny_disc(tmp_path_factory):
    """An 8-demonstration, 64x48 disc-insertion dataset with random distractors."""
    return generate_dataset(TINY_DISC, tmp_path_factory.mktemp("disc") / "tiny", workers=2)


def test_a_disc_dataset_records_its_task_and_is_the_same_whatever_the_workers(tiny_disc, tmp_path):
    manifest = open_dataset(tiny_disc).manifest
    assert manifest["generator"]["task_kind"] == DISC_INSERTION
    assert manifest["task"]["kind"] == DISC_INSERTION and manifest["task"]["episode_steps"] == 33
    assert manifest["generator"]["scene"] == "disc_insertion"  # its own, whatever --scene said
    assert manifest["counts"]["backtrack_samples"] == 0
    assert 28 <= manifest["counts"]["samples"] / 8 <= 38  # about 33 frames each (original)
    inline = generate_dataset(replace(TINY_DISC, test_trajectories=0), tmp_path / "inline")
    stored = json.loads((inline / "manifest.json").read_text())["arrays"]
    assert {k: v["sha256"] for k, v in stored.items()} == {
        k: v["sha256"] for k, v in manifest["arrays"].items()
    }
    test = json.loads((tiny_disc / "test_trajectories.json").read_text())
    assert all(len(spec["distractors"]) == 4 for spec in test)  # stored, replayed exactly


def test_the_expert_inserts_the_disc_on_every_test_trajectory(tiny_disc):
    dataset = open_dataset(tiny_disc)
    task = dataset.task
    results = evaluate_policy(task.expert(), task, episodes.test_episodes(dataset))
    assert [r.success for r in results] == [True] * 3
    without = evaluate_policy(
        task.expert(), task, episodes.test_episodes(dataset, test_distractors="none")
    )
    assert all(r.success for r in without)
    fresh = episodes.test_episodes(dataset, test_distractors="random")
    assert [len(s.distractors) for s in fresh] == [4, 4, 4]  # four new ones, not seven
    assert [s.start_offset for s in fresh] == [s.start_offset for s in dataset.test_trajectories]
    with pytest.raises(ValueError, match="test distractors 'scene' are not offered by the disc"):
        episodes.test_episodes(dataset, test_distractors="scene")


def test_a_grid_refuses_a_test_setting_the_disc_task_lacks_before_any_run_trains(
    tiny_disc, tmp_path, capsys
):
    out = tmp_path / "results"
    args = ["reproduce", "--config", str(ROOT / "configs/attention_coord_32x24.yaml"),
            "--override", str(tiny_override(tiny_disc, tmp_path)), "--seeds", "0",
            "--test-distractors", "dataset", "scene", "--out", str(out)]  # fmt: skip
    assert main(args) != 0
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "test distractors 'scene' are not offered by the disc-insertion task" in line
    assert line.endswith("; no run was started") and not out.exists()


def test_a_crop_policy_trains_and_rolls_out_on_disc_insertion(tiny_disc, tmp_path, capsys):
    args = tiny_config(ROOT / "configs/attention_coord_32x24.yaml", tiny_disc, tmp_path)
    override = ["--config", str(ROOT / "configs/disc_insertion/random.yaml")]
    assert main(["fit", *args[:2], *override, *args[2:], "--data.root", str(tiny_disc),
                 "--trainer.max_epochs", "1"]) == 0  # fmt: skip
    assert "final success rate" in capsys.readouterr().out
    (result,) = (tmp_path / "runs").glob("*/*/result.json")
    summary = json.loads(result.read_text())
    assert summary["task"]["kind"] == DISC_INSERTION and summary["steps"] == 33
    reasons = {"missed the peg", "stuck on the rim", "timed out high"}
    failed = [e for e in summary["episodes"] if not e["success"]]
    assert all(e["failure"] in reasons for e in failed)  # each failure says why
    assert sum(summary["failures_by_reason"].values()) == len(failed)
    # the rule is the disc's place on the peg: no distance threshold, no approach phases
    assert summary["success_threshold_m"] is None and summary["failures_by_phase"] is None


TABLE_9_5_FAMILIES = {  # thesis table 9.5's other rows: config files and what they need
    "full_128x96": (["full_128x96.yaml"], []),
    "soft_context": (["soft_context.yaml"], ["--model.hidden", "16"]),
    "keypoint_controller": (["keypoint_controller.yaml"], ["--model.dsae_checkpoint", "DSAE"]),
    "meta_stn_dsae_guided": (
        ["meta_stn.yaml", "meta/dsae_guided.yaml"],
        ["--model.dsae_checkpoint", "DSAE", "--model.guide_epochs", "1"],
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("family", sorted(TABLE_9_5_FAMILIES))
def test_every_table_9_5_family_trains_and_inserts_on_the_disc_task(
    family, tiny_disc, tiny_dsae, tmp_path, capsys
):
    configs, extra = TABLE_9_5_FAMILIES[family]
    args = tiny_config(ROOT / "configs" / configs[0], tiny_disc, tmp_path, every_n_epochs=1000)
    later = [arg for name in configs[1:] for arg in ("--config", str(ROOT / "configs" / name))]
    disc = ["--config", str(ROOT / "configs/disc_insertion/random.yaml")]
    extra = [str(tiny_dsae) if arg == "DSAE" else arg for arg in extra]
    assert main(["fit", *args[:2], *later, *disc, *args[2:], "--data.root", str(tiny_disc),
                 "--trainer.max_epochs", "1", *extra]) == 0  # fmt: skip
    assert "final success rate" in capsys.readouterr().out
    (result,) = (tmp_path / "runs").glob("*/*/result.json")
    summary = json.loads(result.read_text())
    assert summary["task"]["kind"] == DISC_INSERTION and summary["episodes_count"] == 3


def test_a_reaching_task_without_a_kind_reads_as_reaching():
    data = Task().to_dict()
    assert data["kind"] == REACHING
    del data["kind"]  # a manifest written before task kinds
    assert Task.from_dict(data) == Task()


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--task", "pick"], "error: unknown task 'pick'; choose one of reaching, disc-insertion"),
        (["--task", "disc-insertion", "--distractors", "scene"],
         "error: distractors 'scene' are not offered by the disc-insertion task; choose one of "
         "none, random"),
    ],
)  # fmt: skip
def test_bad_task_options_are_one_line_errors(option, message, tmp_path, capsys):
    assert main(["generate", *option, "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.strip() == message
    assert not (tmp_path / "x").exists()


def test_a_disc_dataset_has_the_originals_39_demonstrations_unless_asked(tmp_path, monkeypatch):
    from lit_attention.cli import commands

    asked = {}

    class Written(list):  # what the command reports of the dataset it wrote
        num_demos = 0

    monkeypatch.setattr(commands, "generate_dataset", lambda config, *a, **k: asked.update(
        demos=config.demos) or tmp_path)  # fmt: skip
    monkeypatch.setattr(commands, "open_dataset", lambda root, verify: Written())
    assert main(["generate", "--task", "disc-insertion", "--out", str(tmp_path / "d"),
                 "--quiet"]) == 0  # fmt: skip
    assert asked["demos"] == 39
    assert main(["generate", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    assert asked["demos"] == 150


def test_a_disc_dataset_opens_under_a_reaching_scene_left_in_the_config(tiny_disc):
    """base.yaml names scene1: a config that adds only the disc task reads the disc's scene,
    as the dataset it would generate has."""
    from datamodules.demonstrations import DemonstrationDataModule

    module = DemonstrationDataModule(
        root=str(tiny_disc), scene="scene1", task_kind=DISC_INSERTION, distractors="random",
        image_width=64, image_height=48,
    )  # fmt: skip
    assert module.generation.scene == module.required["scene"]
    assert module.open().task.kind == DISC_INSERTION
