"""Evaluation-only perturbations: each factor changes what is rendered, deterministically, and
never the episode (its start, its target, its success rule)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from lit_attention import keys
from lit_attention.sim import task as task_module
from lit_attention.sim.camera_robot import CameraIntrinsics
from lit_attention.sim.image_noise import occlusion_box
from lit_attention.sim.layout import episode_rng
from lit_attention.sim.lighting import LIGHT_DIRECTION, LIGHT_DISTANCE, Lighting
from lit_attention.sim.perturb import (
    COMBINED,
    FACTORS,
    STRENGTHS,
    TASK_KINDS,
    Perturbation,
    components,
    factors_for,
    perturbation,
)
from lit_attention.sim.task import DISC_INSERTION, REACHING, Task, make_env

REACHING_TASK = Task()  # Scene 1 at 128x96
DISC_TASK = Task.of_kind(DISC_INSERTION, "scene1", CameraIntrinsics())
SPEC = REACHING_TASK.sample_episode("scene", episode_rng(3, 0))
OTHER_SPEC = REACHING_TASK.sample_episode("scene", episode_rng(3, 1))
DISC_SPEC = DISC_TASK.sample_episode("random", episode_rng(3, 0))
CASES = [(f, s) for f in factors_for(REACHING) for s in STRENGTHS]
CAMERA_CASES = [(f, s) for f in ("camera_mount", "field_of_view") for s in STRENGTHS]
CENTROID_TOLERANCE = 2.0  # px between the target's rendered pixels' centroid and its pixel


def _first_frame(task, spec, chosen=None, segmentation=False) -> dict:
    with make_env(task, chosen, segmentation) as env:
        return env.reset(spec)


@pytest.fixture(scope="module")
def unperturbed() -> dict:
    return _first_frame(REACHING_TASK, SPEC)


def _centroid(mask: np.ndarray) -> np.ndarray:
    """Centroid ``(x, y)`` of a mask in the pixel convention of keys (pixel i spans [i, i+1))."""
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()]) + 0.5


# --- the registry ---------------------------------------------------------------------------
def test_the_registry_offers_every_factor_at_three_strengths():
    assert TASK_KINDS == task_module.TASK_KINDS
    reaching = factors_for(REACHING)
    assert len(reaching) - 1 >= 12 and reaching[-1] == COMBINED
    assert set(reaching[:-1]) == set(FACTORS)
    assert all(len(factor.settings) == len(STRENGTHS) for factor in FACTORS.values())
    disc = factors_for(DISC_INSERTION)
    assert {"distractor_near", "target_hue", "decoy"}.isdisjoint(disc)
    assert {"light_direction", "camera_mount", "field_of_view", "jpeg"} <= set(disc)
    combined = components(perturbation(COMBINED, 2, DISC_INSERTION), DISC_INSERTION)
    assert [part.factor for part in combined] == list(disc[:-1])
    assert {part.strength for part in combined} == {2}


def test_a_perturbation_is_small_picklable_and_describes_itself():
    chosen = perturbation("light_direction", 3, REACHING, seed=5)
    assert pickle.loads(pickle.dumps(chosen)) == chosen
    line = chosen.describe()
    assert "\n" not in line and "(1.0, 0.0, 0.25)" in line and "seed 5" in line


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (("glare", 1, REACHING), ["'glare'", "light_direction", "combined"]),
        (("blur", 0, REACHING), ["0", "1, 2, 3"]),
        (("blur", 4, REACHING), ["4", "1, 2, 3"]),
        (("decoy", 1, DISC_INSERTION), ["'decoy'", "disc-insertion", "light_direction"]),
        (("blur", 1, "juggling"), ["'juggling'", "reaching"]),
    ],
)
def test_bad_input_raises_one_line_naming_the_value_and_the_choices(args, named):
    with pytest.raises(ValueError) as error:
        perturbation(*args)
    message = str(error.value)
    assert "\n" not in message
    for word in named:
        assert word in message


def test_an_environment_refuses_a_factor_its_task_does_not_offer():
    with pytest.raises(ValueError, match="'target_hue' is not offered by the disc-insertion"):
        make_env(DISC_TASK, Perturbation("target_hue", 1))


# --- rendering --------------------------------------------------------------------------------
@pytest.mark.parametrize(("factor", "strength"), CASES)
def test_every_factor_changes_the_first_frame_deterministically(factor, strength, unperturbed):
    chosen = perturbation(factor, strength, REACHING)
    with make_env(REACHING_TASK, chosen) as env:
        first = env.reset(SPEC)[keys.IMAGE]
        env.reset(OTHER_SPEC)
        again = env.reset(SPEC)[keys.IMAGE]
    assert not np.array_equal(first, unperturbed[keys.IMAGE])
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, _first_frame(REACHING_TASK, SPEC, chosen)[keys.IMAGE])


def test_no_perturbation_renders_what_the_environment_always_rendered(unperturbed):
    with make_env(REACHING_TASK, None, segmentation=False) as env:
        obs = env.reset(SPEC)
        assert env.world.lighting == Lighting()
        assert env.world.lighting.camera_image_args() == {
            "lightDirection": list(LIGHT_DIRECTION),
            "lightDistance": LIGHT_DISTANCE,
        }
        assert env.world.intrinsics is env.intrinsics
    assert keys.TARGET_MASK not in obs
    for key, value in unperturbed.items():
        np.testing.assert_array_equal(obs[key], value)


@pytest.mark.parametrize("factor", factors_for(REACHING))
def test_no_factor_changes_the_episode(factor):
    """The camera robot's start and path, the target and the success verdicts stay."""
    chosen = perturbation(factor, 3, REACHING)
    expert = REACHING_TASK.expert()
    runs = []
    for perturbed in (None, chosen):
        with make_env(REACHING_TASK, perturbed) as env:
            obs = env.reset(SPEC, render=False)
            steps = [(obs, {})]
            for _ in range(30):
                steps.append(env.step(expert.act(steps[-1][0]), render=False))
        runs.append(steps)
    for (plain, plain_info), (moved, moved_info) in zip(*runs, strict=True):
        for key in (keys.CAMERA_POSE, keys.RELATIVE_POSE, keys.TARGET_POINT):
            np.testing.assert_array_equal(plain[key], moved[key])
        assert plain_info == moved_info
    assert runs[1][-1][1]["success"]


@pytest.mark.parametrize(("factor", "strength"), CAMERA_CASES)
def test_the_target_pixel_follows_the_camera_that_renders(factor, strength, unperturbed):
    chosen = perturbation(factor, strength, REACHING)
    expert = REACHING_TASK.expert()
    with make_env(REACHING_TASK, chosen, segmentation=True) as env:
        obs = env.reset(SPEC)
        assert not np.array_equal(obs[keys.TARGET_PIXEL], unperturbed[keys.TARGET_PIXEL])
        for step in range(19):  # to about 20 cm from the target
            if step % 6 == 0:
                error = _centroid(obs[keys.TARGET_MASK]) - obs[keys.TARGET_PIXEL]
                assert np.linalg.norm(error) < CENTROID_TOLERANCE, (step, error)
            obs, _ = env.step(expert.act(obs))


def test_segmentation_adds_the_target_mask_from_the_same_render(unperturbed):
    obs = _first_frame(REACHING_TASK, SPEC, segmentation=True)
    mask = obs[keys.TARGET_MASK]
    assert mask.dtype == bool and mask.shape == (96, 128) and mask.any()
    np.testing.assert_array_equal(obs[keys.IMAGE], unperturbed[keys.IMAGE])
    error = _centroid(mask) - obs[keys.TARGET_PIXEL]
    assert np.linalg.norm(error) < CENTROID_TOLERANCE


def test_segmentation_of_disc_insertion_is_the_peg():
    plain = _first_frame(DISC_TASK, DISC_SPEC)
    obs = _first_frame(DISC_TASK, DISC_SPEC, segmentation=True)
    mask = obs[keys.TARGET_MASK]
    assert mask.dtype == bool and mask.shape == (96, 128) and mask.any()
    np.testing.assert_array_equal(obs[keys.IMAGE], plain[keys.IMAGE])
    x, y = np.floor(obs[keys.TARGET_PIXEL]).astype(int)
    assert mask[y, x]


@pytest.mark.parametrize("factor", factors_for(DISC_INSERTION))
def test_every_disc_factor_changes_the_frame_not_the_episode(factor):
    chosen = perturbation(factor, 2, DISC_INSERTION)
    plain = _first_frame(DISC_TASK, DISC_SPEC)
    with make_env(DISC_TASK, chosen) as env:
        obs = env.reset(DISC_SPEC)
        np.testing.assert_array_equal(env.reset(DISC_SPEC)[keys.IMAGE], obs[keys.IMAGE])
    assert not np.array_equal(obs[keys.IMAGE], plain[keys.IMAGE])
    np.testing.assert_array_equal(obs[keys.CAMERA_POSE], plain[keys.CAMERA_POSE])


@pytest.mark.parametrize("kind", TASK_KINDS)
def test_combined_runs_an_episode_of_either_task(kind):
    task, spec = (REACHING_TASK, SPEC) if kind == REACHING else (DISC_TASK, DISC_SPEC)
    chosen = perturbation(COMBINED, 2, kind, seed=1)
    expert = task.expert()
    with make_env(task, chosen, segmentation=True) as env:
        obs = env.reset(spec)
        for _ in range(3):
            obs, info = env.step(expert.act(obs))
    assert obs[keys.IMAGE].shape == (96, 128, 3) and obs[keys.TARGET_MASK].any()
    assert info["step"] == 3


@pytest.mark.parametrize("fraction", FACTORS["occlusion"].settings)
def test_the_occluding_patch_covers_its_fraction_of_the_image(fraction):
    x0, y0, x1, y1 = occlusion_box((96, 128, 3), fraction, np.random.default_rng(0))
    assert 0 <= x0 < x1 <= 128 and 0 <= y0 < y1 <= 96
    assert (x1 - x0) * (y1 - y0) / (96 * 128) == pytest.approx(fraction, rel=0.1)


def test_sensor_noise_is_drawn_per_frame_yet_repeats_with_the_episode():
    chosen = perturbation("sensor_noise", 2, REACHING)
    still = np.zeros(6)
    with make_env(REACHING_TASK, chosen) as env:
        first = [env.reset(SPEC)[keys.IMAGE], env.step(still)[0][keys.IMAGE]]
        again = [env.reset(SPEC)[keys.IMAGE], env.step(still)[0][keys.IMAGE]]
    assert not np.array_equal(first[0], first[1])
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
