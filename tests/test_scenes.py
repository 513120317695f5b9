"""Readable targets: every attention window shows detail, caches carry their render settings."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from lit_attention.cli import main
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.data.config import GenerationConfig
from lit_attention.data.generate import generate_dataset
from lit_attention.data.inspect import crop_informativeness
from lit_attention.eval.episodes import check_render_settings
from lit_attention.runs.evaluation import evaluate_checkpoint
from lit_attention.sim.scenes import SCENES
from lit_attention.sim.task import make_env
from lit_attention.sim.textures import target_texture

BLANK_32X24_OVERALL = 0.01  # at most 1% blank 32x24 windows over all frames
BLANK_32X24_CLOSE = 0.02  # and at most 2% within 10 cm of the target centre


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_no_attention_window_is_blank(scene, tmp_path):
    config = GenerationConfig(scene=scene, distractors="scene", demos=4, test_trajectories=1)
    dataset = open_dataset(generate_dataset(config, tmp_path / scene))
    blank = crop_informativeness(dataset)
    assert blank["band_frames"][0] > 40  # the hover and backtrack frames are there
    window = blank["windows"]["32x24"]
    assert window["all"] <= BLANK_32X24_OVERALL
    assert window["bands"][0] <= BLANK_32X24_CLOSE


def test_target_texture_is_asymmetric_and_deterministic():
    texture = target_texture(SCENES["scene1"])
    assert (texture == target_texture(SCENES["scene1"])).all()
    for turns in (1, 2, 3):  # no quarter turn or mirror image looks the same
        assert np.abs(np.rot90(texture, turns).astype(int) - texture).mean() > 20
    assert np.abs(texture[:, ::-1].astype(int) - texture).mean() > 20


def test_old_cache_format_is_refused_with_the_regenerate_command(tmp_path, tiny_dataset):
    copy = tmp_path / "old"
    shutil.copytree(tiny_dataset, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["format_version"] = 1
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="lit-attention generate --scene scene1 .*--overwrite"):
        open_dataset(copy)


def test_rollouts_render_like_the_dataset(tmp_path, tiny_dataset):
    config = GenerationConfig(demos=5, test_trajectories=1, width=64, height=48, supersample=2)
    supersampled = open_dataset(generate_dataset(config, tmp_path / "ss2"))
    task = supersampled.task
    assert task.supersample == 2
    spec = supersampled.test_trajectories[0]
    with make_env(task) as env:
        first = env.reset(spec)["image"]
    with make_env(open_dataset(tiny_dataset).task) as env:
        plain = env.reset(spec)["image"]
    assert not np.array_equal(first, plain)
    check_render_settings(supersampled.render_settings, supersampled)
    with pytest.raises(ValueError, match="renderer.supersample 2 in training, 1 here"):
        check_render_settings(supersampled.render_settings, open_dataset(tiny_dataset))


def test_evaluate_refuses_a_dataset_rendered_differently(tmp_path, tiny_dataset, capsys):
    config = tmp_path / "c.yaml"
    config.write_text(
        "model: lit_attention.models.baselines.RelativeBaseline\n"
        f"data:\n  root: {tiny_dataset}\n"
        f"trainer:\n  max_epochs: 1\n  default_root_dir: {tmp_path}\n  logger: false\n"
        "  enable_progress_bar: false\n  callbacks: []\n"
    )
    assert main(["fit", "--config", str(config)]) == 0
    (ckpt,) = tmp_path.rglob("*.ckpt")
    other = GenerationConfig(demos=5, test_trajectories=1, width=64, height=48, supersample=2)
    generate_dataset(other, tmp_path / "ss2")
    with pytest.raises(ValueError, match="rendered differently"):
        evaluate_checkpoint(str(ckpt), data=str(tmp_path / "ss2"), out=str(tmp_path / "r.json"))
    assert main(["evaluate", "--ckpt", str(ckpt), "--data", str(tmp_path / "ss2"),
                 "--out", str(tmp_path / "r.json"), "--quiet"]) == 2  # fmt: skip
    assert "rendered differently" in capsys.readouterr().err


def test_inspect_reports_blank_windows_and_hidden_starts(tiny_dataset, capsys):
    assert main(["inspect", str(tiny_dataset)]) == 0
    out = capsys.readouterr().out
    assert "blank windows  grey-level std < 5" in out
    assert "start with the target centre outside the image" in out


def test_failures_are_broken_down_by_phase_and_start_yaw():
    from lit_attention.eval.metrics import episode_result, summarise

    results = [
        episode_result([0.5, 0.3, 0.01], True, start_yaw=0.1),  # success
        episode_result([0.5, 0.4, 0.35], False, start_yaw=-0.4),  # never near: far
        episode_result([0.5, 0.08, 0.09], False, start_yaw=0.7),  # inside 11 cm, never 3 cm
        episode_result([0.5, 0.02, 0.01, 0.2], False, start_yaw=-0.9),  # reached, then ran away
    ]
    summary = summarise(results)
    assert summary["failures_by_phase"] == {
        "far": 1, "slow_down": 1, "hover": 1, "left_at_step": [3],
    }  # fmt: skip
    bands = summary["success_by_start_yaw"]
    assert bands["0-0.3"] == {"success_rate": 1.0, "episodes": 1}
    assert bands[">0.6"] == {"success_rate": 0.0, "episodes": 2}
