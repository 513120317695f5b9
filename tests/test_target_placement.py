"""Random target placement: the target stands somewhere new in every episode."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from datamodules.demonstrations import DemonstrationDataModule
from lit_attention import keys
from lit_attention.data.cache import ARRAY_FILES, DatasetError, open_dataset
from lit_attention.data.config import GenerationConfig
from lit_attention.data.generate import generate_dataset
from lit_attention.data.inspect import format_summary, preview_montage, summarise
from lit_attention.eval import episodes
from lit_attention.eval.rollout import evaluate_policy
from lit_attention.sim.expert import expert_action
from lit_attention.sim.layout import RANDOM_TARGET_XY
from lit_attention.sim.task import make_env

from .conftest import TINY
from .tiny import generate_error

PLACED = replace(TINY, demos=6, target_placement="random-yaw")

# The tiny fixed dataset's episode files before target placement existed (its arrays are
# pinned in test_dart.CLEAN_SHA256): a fixed target must write exactly what it wrote.
FIXED_SPECS_SHA256 = {
    "demos.json": "572d37b0d99d191863753d3213a6ae8ce5d9ac52bea539878ad7cdb525265e48",
    "test_trajectories.json": "e404574eccfb83030d7b9a0fabe4ad5a35918aa8a9c7bce182009caaa9c091e4",
}


@pytest.fixture(scope="module")
def placed_dataset(tmp_path_factory):
    return generate_dataset(PLACED, tmp_path_factory.mktemp("placed") / "random")


def _sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_fixed_target_writes_the_episodes_it_always_wrote(tiny_dataset):
    assert {name: _sha256(tiny_dataset / name) for name in FIXED_SPECS_SHA256} == (
        FIXED_SPECS_SHA256
    )
    dataset = open_dataset(tiny_dataset)
    assert dataset.manifest["generator"]["target_placement"] == "fixed"
    assert all(spec.target is None for spec in dataset.demos + dataset.test_trajectories)


def test_every_episode_places_its_target_on_the_table_clear_of_distractors(placed_dataset):
    dataset = open_dataset(placed_dataset)
    assert dataset.task.target_placement == "random-yaw"
    specs = dataset.demos + dataset.test_trajectories
    places = np.array([[s.target.x, s.target.y, s.target.yaw] for s in specs])
    assert np.abs(places[:, :2]).max() <= RANDOM_TARGET_XY
    assert (places[:, 2] >= 0).all() and (places[:, 2] < 2 * np.pi).all()
    assert len(np.unique(places[:, 0])) == len(specs)  # a new place every episode
    for spec in specs:
        for d in spec.distractors:  # the rejection rule holds around the moved target
            gap = np.linalg.norm(np.array(d.position[:2]) - spec.target.xy)
            assert gap >= max(d.size) + 0.05 - 1e-9


def test_an_unturned_placement_puts_the_target_at_the_same_places(tmp_path, placed_dataset):
    unturned = replace(PLACED, demos=3, test_trajectories=2, target_placement="random")
    dataset = open_dataset(generate_dataset(unturned, tmp_path / "unturned"))
    turned = open_dataset(placed_dataset)
    pairs = zip(dataset.demos + dataset.test_trajectories,
                turned.demos[:3] + turned.test_trajectories[:2], strict=True)  # fmt: skip
    for spec, same in pairs:
        assert spec.target.yaw == 0.0 and same.target.yaw != 0.0
        assert (spec.target.x, spec.target.y) == (same.target.x, same.target.y)
        assert spec.start_offset == same.start_offset and spec.distractors == same.distractors


def test_labels_lead_to_each_demonstrations_own_target(placed_dataset):
    dataset = open_dataset(placed_dataset)
    poses = np.asarray(dataset.arrays[keys.CAMERA_POSE], dtype=np.float64)
    targets = dataset.target_points()
    expected = np.stack(
        [expert_action(p[:3], p[3:], t) for p, t in zip(poses, targets, strict=True)]
    )
    np.testing.assert_allclose(dataset.arrays[keys.ACTION], expected, atol=2e-4)
    arrivals = [s.stop - 1 for s in dataset.demo_slices()]
    assert np.linalg.norm(poses[arrivals, :3] - targets[arrivals], axis=1).max() < 0.02
    near = dataset.task.near_target(poses, targets)
    assert 0 < near.mean() < 1  # the slow-down radius is measured around each target


def test_the_stored_target_pixel_lies_on_the_targets_mask(placed_dataset):
    dataset = open_dataset(placed_dataset)
    pixels = np.asarray(dataset.arrays[keys.TARGET_PIXEL])
    with make_env(dataset.task) as env:
        for index, demo in enumerate(dataset.demo_slices()):
            observation = env.reset(dataset.demos[index])  # replayed: the first frame again
            np.testing.assert_array_equal(
                observation[keys.IMAGE], dataset.arrays[keys.IMAGE][demo.start]
            )
            _, mask = env.render_segmentation()
            x, y = pixels[demo.start].astype(int)
            # the target is about 3 pixels wide at 64x48: its centre's projection may fall on
            # the neighbour of a pixel whose centre the silhouette covers
            around = mask[max(y - 1, 0) : y + 2, max(x - 1, 0) : x + 2]
            assert (around == env.target_body).any(), index


def test_placement_is_deterministic_and_independent_of_workers(tmp_path, placed_dataset):
    again = generate_dataset(PLACED, tmp_path / "again", workers=2)
    for name in ("demos.json", "test_trajectories.json", *ARRAY_FILES.values()):
        assert (again / name).read_bytes() == (placed_dataset / name).read_bytes(), name
    other = open_dataset(generate_dataset(replace(PLACED, seed=5, demos=2), tmp_path / "other"))
    assert other.demos[1].target != open_dataset(placed_dataset).demos[1].target


def test_the_expert_reaches_every_randomly_placed_test_target(placed_dataset):
    dataset = open_dataset(placed_dataset)
    for mode in ("dataset", "none", "random"):
        specs = episodes.test_episodes(dataset, test_distractors=mode)
        assert [s.target for s in specs] == [s.target for s in dataset.test_trajectories]
        results = evaluate_policy(dataset.task.expert(), dataset.task, specs)
        assert all(r.success for r in results), mode


def _white_rows(montage: np.ndarray) -> np.ndarray:
    """Rows of the first tile holding label text (pure white pixels)."""
    return np.flatnonzero((montage[:40, :100] == 255).all(axis=2).any(axis=1))


def test_inspect_shows_the_placement(tiny_dataset, placed_dataset):
    dataset = open_dataset(placed_dataset)
    assert "target placement: random" in format_summary(summarise(dataset))
    placed = _white_rows(preview_montage(dataset, demos=2, columns=2))
    fixed = _white_rows(preview_montage(open_dataset(tiny_dataset), demos=2, columns=2))
    assert placed.max() > fixed.max() + 8  # a second label line: the target's place


def test_the_datamodule_checks_the_placement(tiny_dataset, placed_dataset):
    with pytest.raises(DatasetError, match="target_placement='fixed'.*data.target_placement"):
        DemonstrationDataModule(str(tiny_dataset), target_placement="random").open()
    assert DemonstrationDataModule(str(placed_dataset), target_placement="random-yaw").open()


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["--target-placement", "sideways"], ["'sideways'", "fixed, random, random-yaw"]),
        (
            ["--task", "disc-insertion", "--target-placement", "random"],
            ["not offered by the disc-insertion task", "fixed"],
        ),
    ],
)
def test_bad_placement_is_one_error_line(tmp_path, args, fragments):
    error = generate_error(args, tmp_path / "x")
    assert all(fragment in error for fragment in fragments), error


def test_generation_config_names_the_bad_placement():
    with pytest.raises(ValueError, match="target placement 'left' is not offered.*fixed, random"):
        GenerationConfig(target_placement="left").validate()


def test_the_pose_probe_scores_inputs_against_the_mean_action(tiny_dataset):
    result = subprocess.run(
        [sys.executable, "docs/pose_probe.py", "--data", str(tiny_dataset), "--inputs",
         "camera_pose", "--epochs", "20", "--json"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    scores = json.loads(result.stdout.splitlines()[-1])["val_mse"]
    assert 0 < scores["camera_pose"] < scores["mean action"]
