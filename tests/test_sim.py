"""Simulator, expert and projection checks."""

from __future__ import annotations

import numpy as np
import pytest

from lit_attention import keys
from lit_attention.sim.camera_robot import (
    CameraIntrinsics,
    CameraRobot,
    euler_to_matrix,
    matrix_to_euler,
    wrap_angle,
)
from lit_attention.sim.env import ReachingEnv
from lit_attention.sim.expert import (
    ARRIVAL_TOLERANCE,
    SLOWDOWN_RADIUS,
    demonstrate,
    expert_action,
)
from lit_attention.sim.layout import add_random_distractors, sample_episode
from lit_attention.sim.scenes import DISTRACTOR_MODES, SCENES, EpisodeSpec, get_scene

SMALL = CameraIntrinsics(width=32, height=24)


@pytest.fixture(scope="module")
def env():
    with ReachingEnv("scene1", SMALL) as environment:
        yield environment


def _demo(env, seed: int, mode: str = "scene"):
    rng = np.random.default_rng(seed)
    spec = sample_episode(env.scene, mode, rng)
    return demonstrate(env, spec, rng)


def test_euler_round_trip_matches_pybullet_convention():
    import pybullet

    euler = np.array([0.3, -0.2, 1.1])
    quaternion = pybullet.getQuaternionFromEuler(euler.tolist())
    expected = np.array(pybullet.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
    np.testing.assert_allclose(euler_to_matrix(euler), expected, atol=1e-9)
    np.testing.assert_allclose(matrix_to_euler(expected), euler, atol=1e-9)


def test_wrap_angle_range():
    wrapped = wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi + 0.1, -0.5]))
    np.testing.assert_allclose(wrapped, [-np.pi, -np.pi, -np.pi + 0.1, -0.5], atol=1e-12)


def test_camera_robot_integrates_actions():
    robot = CameraRobot(np.zeros(3), np.zeros(3))
    robot.apply(np.array([1.0, 0, 0, 0, 0, 2.0]))
    np.testing.assert_allclose(robot.pose, [0.05, 0, 0, 0, 0, 0.1])
    with pytest.raises(ValueError, match="6 finite numbers"):
        robot.apply(np.array([np.nan] * 6))


def test_expert_reaches_within_tolerance(env):
    demo = _demo(env, 1)
    arrival = demo.samples[demo.steps_to_arrival]
    distance = np.linalg.norm(arrival[keys.CAMERA_POSE][:3] - env.target_point)
    assert distance <= ARRIVAL_TOLERANCE + 1e-6
    np.testing.assert_allclose(arrival[keys.CAMERA_POSE][3:], 0.0, atol=0.02)
    assert env.distance() <= ARRIVAL_TOLERANCE  # the backtrack ends on the target too


def test_mean_steps_to_arrival_matches_thesis(env):
    steps = [_demo(env, seed).steps_to_arrival for seed in range(50)]
    assert abs(np.mean(steps) - 29) <= 4, np.mean(steps)


def test_labels_follow_slowdown_rule(env):
    demo = _demo(env, 2)
    for sample in demo.samples:
        pose = sample[keys.CAMERA_POSE].astype(np.float64)
        delta = env.target_point - pose[:3]
        distance = np.linalg.norm(delta)
        action = sample[keys.ACTION]
        if distance <= ARRIVAL_TOLERANCE:
            np.testing.assert_array_equal(action, 0.0)
        elif distance > SLOWDOWN_RADIUS:
            assert np.linalg.norm(action[:3]) == pytest.approx(1.0, abs=1e-4)  # 5 cm a step
            np.testing.assert_allclose(action[3:] * distance, wrap_angle(-pose[3:]), atol=1e-4)
        else:  # each step covers a third of what is left
            np.testing.assert_allclose(action[:3] * 0.05, delta / 3, atol=1e-5)


def test_backtrack_frames_follow_zero_label_at_first_arrival(env):
    demo = _demo(env, 3)
    arrival = demo.steps_to_arrival
    flags = [s[keys.IS_BACKTRACK] for s in demo.samples]
    assert not any(flags[: arrival + 1]) and all(flags[arrival + 1 :])
    assert len(flags) - arrival - 1 >= 3
    np.testing.assert_array_equal(demo.samples[arrival][keys.ACTION], 0.0)
    pushed = demo.samples[arrival + 1][keys.CAMERA_POSE][:3]
    overshoot = np.linalg.norm(pushed - env.target_point)
    assert 0.01 - 1e-3 <= overshoot <= 0.017 + 1e-3  # U(3, 5) cm through the slow-down rule


def test_projected_pixel_lies_on_rendered_target():
    intrinsics = CameraIntrinsics(width=128, height=96)
    with ReachingEnv("scene1", intrinsics) as env:
        checked = 0
        for seed in range(4):
            rng = np.random.default_rng(seed)
            demo = demonstrate(env, sample_episode(env.scene, "none", rng), rng)
            for sample in demo.samples[::3]:
                env.camera.teleport(sample[keys.CAMERA_POSE][:3], sample[keys.CAMERA_POSE][3:])
                _, mask = env.render_segmentation()
                x, y = np.floor(sample[keys.TARGET_PIXEL]).astype(int)
                if 0 <= x < intrinsics.width and 0 <= y < intrinsics.height:
                    assert mask[y, x] == env.target_body, (seed, x, y)
                    checked += 1
        assert checked > 20


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_every_scene_and_mode_renders(scene):
    with ReachingEnv(scene, SMALL) as env:
        for mode in DISTRACTOR_MODES:
            spec = sample_episode(env.scene, mode, np.random.default_rng(0))
            expected = {"none": 0, "scene": len(env.scene.distractors)}
            assert len(spec.distractors) == expected.get(mode, len(env.scene.distractors) + 3)
            obs = env.reset(spec)
            assert obs[keys.IMAGE].shape == (24, 32, 3) and obs[keys.IMAGE].dtype == np.uint8
            _, mask = env.render_segmentation()
            assert env.target_body in mask


def test_scene_distractor_counts_match_thesis():
    assert [len(SCENES[f"scene{k}"].distractors) for k in range(1, 6)] == [3, 3, 11, 7, 8]
    assert len({s.target_shape for s in SCENES.values()}) == 5


def test_random_distractors_keep_clearance():
    scene = get_scene("scene3")
    for seed in range(20):
        spec = sample_episode(scene, "scene", np.random.default_rng(seed))
        spec = add_random_distractors(spec, scene, np.random.default_rng(seed + 100))
        centres = [np.zeros(2)]
        for d in spec.distractors:
            assert all(0.02 <= s <= 0.2 for s in d.size)
            assert d.position[2] == pytest.approx(d.size[2] / 2)  # resting on the table
            centres.append(np.asarray(d.position[:2]))
        assert len(spec.distractors) == len(scene.distractors) + 3
        for i, d in enumerate(spec.distractors, start=1):  # each keeps clear of those before
            for other in centres[:i]:
                assert np.linalg.norm(centres[i] - other) >= max(d.size) + 0.05 - 1e-9


def test_episode_spec_round_trips_through_json():
    import json

    spec = sample_episode(get_scene("scene2"), "random", np.random.default_rng(5))
    again = EpisodeSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec


def test_unknown_scene_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown scene 'scene9'; choose one of scene1"):
        get_scene("scene9")


def test_expert_action_is_zero_on_target():
    np.testing.assert_array_equal(expert_action(np.zeros(3), np.zeros(3), np.zeros(3)), 0.0)
