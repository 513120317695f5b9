"""DART: noise-injected demonstrations with clean labels at the states visited."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from datamodules.demonstrations import DemonstrationDataModule
from lit_attention import keys
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.data.generate import generate_dataset
from lit_attention.data.inspect import lateral_deviation
from lit_attention.sim.expert import expert_action
from lit_attention.sim.scenes import get_scene

from .conftest import TINY

NOISY = replace(TINY, expert_noise=0.4)

# The tiny dataset's array checksums before DART existed: noise 0 must keep them.
CLEAN_SHA256 = {
    "action": "f1846a7772088530496cbf23b6fe08528d1ba5325d503e04ea86de79002e75fa",
    "camera_pose": "a7732067d91afbbc4316e869c1935fe8ed3e4ab7597304b57db619ad794a88ab",
    "demo_index": "0e520c9ff1ba21ef079d427d5e0ab684ddddf322cbfbd1b7c43315cf518107a8",
    "image": "d33fa96c08f1caf8b8cb7bc2cbdf182cb7e85118614fc8c7108daa451b785c66",
    "is_backtrack": "2f3eaab8d45554f20e7137e9ccc1a1857fa762c7a99171a4376cadbb620c1042",
    "relative_pose": "54bbeea19709df39c4cf77ac58bb08f09eab3083e5b3d0363ea33e7738211764",
    "step_index": "4e51691135bf5e06f35bbb553cfe7dc172d89a75a9c5bbb179e9819ecc187aa5",
    "target_pixel": "71c2709e0208d7321ce991e7a8a01e02208a37a65beb2c5ff8a664cb715768a1",
}


@pytest.fixture(scope="module")
def noisy_dataset(tmp_path_factory):
    return generate_dataset(NOISY, tmp_path_factory.mktemp("dart") / "noisy")


def test_noise_zero_is_the_thesis_dataset_byte_for_byte(tiny_dataset):
    manifest = open_dataset(tiny_dataset).manifest
    assert {key: entry["sha256"] for key, entry in manifest["arrays"].items()} == CLEAN_SHA256
    assert manifest["generator"]["expert_noise"] == 0.0


def test_labels_are_the_expert_at_the_visited_poses(noisy_dataset):
    dataset = open_dataset(noisy_dataset)
    assert dataset.manifest["generator"]["expert_noise"] == 0.4
    poses = np.asarray(dataset.arrays[keys.CAMERA_POSE], dtype=np.float64)
    actions = np.asarray(dataset.arrays[keys.ACTION])
    target = get_scene(dataset.scene).target_point()
    expected = np.stack([expert_action(p[:3], p[3:], target) for p in poses])
    np.testing.assert_allclose(actions, expected, atol=2e-4)
    # ...and the camera did not execute them: consecutive poses differ from pose + dt * label
    approach = ~np.asarray(dataset.arrays[keys.IS_BACKTRACK])
    step = np.diff(poses[:, :3], axis=0)[approach[:-1] & approach[1:]]
    planned = 0.05 * actions[:-1, :3][approach[:-1] & approach[1:]]
    assert np.abs(step - planned).max() > 5e-3


def test_noise_keeps_the_episodes_and_makes_paths_wander(noisy_dataset, tiny_dataset):
    clean, noisy = open_dataset(tiny_dataset), open_dataset(noisy_dataset)
    assert [d.to_dict() for d in noisy.demos] == [d.to_dict() for d in clean.demos]
    assert (noisy_dataset / "test_trajectories.json").read_bytes() == (
        tiny_dataset / "test_trajectories.json"
    ).read_bytes()
    starts = [  # the same start poses
        np.asarray(d.arrays[keys.CAMERA_POSE])[[s.start for s in d.demo_slices()]]
        for d in (clean, noisy)
    ]
    np.testing.assert_array_equal(*starts)
    assert lateral_deviation(clean)["p90"] < 1e-3  # the clean expert flies straight
    deviation = lateral_deviation(noisy)
    assert 0.02 < deviation["median"] <= deviation["p90"]


class _Stop(Exception):
    pass


def _interrupted(config, out, after: int) -> None:
    """Generate ``out`` until ``after`` demonstrations are done, then stop as a kill would."""

    def progress(done: int, total: int) -> None:
        if done >= after:
            raise _Stop

    with pytest.raises(_Stop):
        generate_dataset(config, out, progress=progress)


def test_noisy_generation_is_independent_of_workers_and_resumption(tmp_path, noisy_dataset):
    again = generate_dataset(NOISY, tmp_path / "again", workers=2)
    for name in ("images.npy", "actions.npy", "camera_pose.npy", "manifest.json"):
        assert (again / name).read_bytes() == (noisy_dataset / name).read_bytes(), name
    _interrupted(NOISY, tmp_path / "resumed", after=4)
    resumed = generate_dataset(NOISY, tmp_path / "resumed", resume=True)
    for name in ("images.npy", "actions.npy", "manifest.json"):
        assert (resumed / name).read_bytes() == (noisy_dataset / name).read_bytes(), name


def test_resume_refuses_another_noise(tmp_path):
    _interrupted(replace(TINY, demos=3), tmp_path / "d", after=1)
    with pytest.raises(ValueError, match=r"expert_noise=0.0 \(asked 0.4\)"):
        generate_dataset(replace(TINY, demos=3, expert_noise=0.4), tmp_path / "d", resume=True)


def test_the_datamodule_refuses_a_dataset_of_another_noise(noisy_dataset, tiny_dataset):
    with pytest.raises(DatasetError, match="expert_noise=0.0 but the config says"):
        DemonstrationDataModule(root=str(tiny_dataset), expert_noise=0.4).open()
    assert DemonstrationDataModule(root=str(noisy_dataset), expert_noise=0.4).open()


@pytest.mark.parametrize("noise", ["-0.1", "1.5"])
def test_bad_noise_is_one_error_line(noise, tmp_path):
    out = tmp_path / "x"
    command = [sys.executable, "-m", "lit_attention", "generate", "--expert-noise", noise,
               "--demos", "8", "--out", str(out)]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "--expert-noise must be in 0..1" in errors[0]
    assert noise in errors[0] and not out.exists()
