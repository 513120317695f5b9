"""The disc insertion task: its physics (IK, the held disc, the peg), its rules and expert, and
its environment's interface, which must be the reaching environment's."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from lit_attention import keys
from lit_attention.sim import disc_insertion as task
from lit_attention.sim.camera_robot import CameraIntrinsics, euler_to_matrix
from lit_attention.sim.disc_env import DiscInsertionEnv
from lit_attention.sim.env import ReachingEnv
from lit_attention.sim.layout import episode_rng
from lit_attention.sim.scenes import EpisodeSpec

EXPERT_STARTS = 12  # random start offsets the expert must succeed from
STEP_CAP = 60  # far beyond the expert's ~32 steps
RESTING_HEIGHT = task.PEG_HEIGHT + task.DISC_THICKNESS / 2  # disc centre lying on the peg top
PENETRATION = 0.003  # how far the arm's full push may sink the disc into the peg (m)
TRACKING_TOLERANCE, ANGLE_TOLERANCE_DEG = 0.003, 0.5
HELD_TOLERANCE = 0.002  # the constraint's give between hand and disc, pushed hard (m)
DOWN = np.array([0.0, 0.0, -0.25, 0.0, 0.0, 0.0])  # straight down at the insertion speed
LOW_START = 0.09  # starting disc height for the contact tests: 4.5 cm over the peg top


@pytest.fixture(scope="module")
def env():
    with DiscInsertionEnv() as environment:
        yield environment


def _low_start(dx: float) -> EpisodeSpec:
    """The disc level at ``LOW_START``, ``dx`` off the peg axis."""
    return EpisodeSpec((dx, 0.0, LOW_START - task.NOMINAL_START[2], 0.0, 0.0, 0.0))


def _push_down(env: DiscInsertionEnv, dx: float, steps: int = 20) -> tuple[list[float], dict]:
    env.reset(_low_start(dx), render=False)
    heights, info = [], {}
    for _ in range(steps):
        _, info = env.step(DOWN, render=False)
        heights.append(float(env.disc_pose()[2]))
    return heights, info


def _run_expert(env: DiscInsertionEnv, spec: EpisodeSpec, render: bool = False):
    """Steps until the expert's zero label; checks the joint limits on the way."""
    env.reset(spec, render=render)
    info, frames = {}, []
    for step in range(STEP_CAP):
        action = task.expert_action(env.disc_pose()[:3])
        if not action.any():
            return step, info, frames
        assert not action[3:].any(), "the expert's rotation label is zero"
        obs, info = env.step(action, render=render)
        frames.append(obs)
        joints = env.arm.joint_positions()
        assert np.all(joints >= env.arm.lower) and np.all(joints <= env.arm.upper)
    raise AssertionError(f"the expert did not arrive in {STEP_CAP} steps")


def test_task_logic_runs_without_pybullet():
    code = (
        "import sys, lit_attention.sim.disc_insertion; "
        "assert 'pybullet' not in sys.modules, 'disc_insertion pulled PyBullet in'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_observation_has_the_reaching_environments_keys_dtypes_and_shapes(env):
    intrinsics = CameraIntrinsics(128, 96)
    with ReachingEnv("scene1", intrinsics) as reaching:
        expected = reaching.reset(EpisodeSpec((0.0,) * 6))
        _, expected_info = reaching.step(np.zeros(6))
    spec = task.sample_episode("random", episode_rng(0, 0))
    for obs in (env.reset(spec), env.step(np.zeros(6))[0]):
        assert set(obs) == set(expected)
        for key, value in expected.items():
            assert obs[key].dtype == value.dtype and obs[key].shape == value.shape, key
    _, info = env.step(np.zeros(6))
    assert set(expected_info) <= set(info) and "failure" in info


def test_expert_inserts_the_disc_from_random_starts(env):
    steps = []
    for index in range(EXPERT_STARTS):
        spec = task.sample_episode("random", episode_rng(7, index))
        arrival, info, _ = _run_expert(env, spec)
        assert info["success"] and info["failure"] is None, (index, info)
        assert env.distance() <= task.ARRIVAL_TOLERANCE
        steps.append(arrival)
    assert abs(np.mean(steps) - task.EPISODE_STEPS) <= 3, steps  # the original's 33 frames


def test_ik_holds_the_disc_on_the_commanded_pose(env):
    env.reset(EpisodeSpec((0.05, -0.05, 0.0, 0.05, -0.03, 0.1)), render=False)
    start = env.disc_pose()
    action = np.array([0.1, -0.15, -0.2, 0.2, -0.1, -0.3])
    for step in range(1, 7):
        env.step(action, render=False)
        wanted, reached = start + step * env.camera.dt * action, env.disc_pose()
        assert np.linalg.norm(reached[:3] - wanted[:3]) < TRACKING_TOLERANCE
        turn = euler_to_matrix(wanted[3:]).T @ euler_to_matrix(reached[3:])
        angle = np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1)))
        assert angle < ANGLE_TOLERANCE_DEG


@pytest.mark.parametrize("dx", [0.02, 0.035, 0.05])
def test_peg_stops_a_disc_pushed_down_onto_its_top(env, dx):
    heights, info = _push_down(env, dx)
    assert min(heights) > RESTING_HEIGHT - PENETRATION > task.PEG_HEIGHT
    assert info["failure"] == task.STUCK_ON_RIM and not info["success"]
    held, _ = env.arm.held_frame()
    assert np.linalg.norm(held - env.disc_pose()[:3]) < HELD_TOLERANCE  # still in the hand


def test_disc_on_the_axis_slides_over_the_peg_and_is_inserted(env):
    heights, info = _push_down(env, 0.0, steps=6)
    assert min(heights) < task.SEATED_BAND[1] and info["success"]


def test_disc_beside_the_peg_reaches_the_table_and_misses(env):
    heights, info = _push_down(env, task.DISC_RADIUS + task.PEG_RADIUS + 0.01)
    assert min(heights) < task.SEATED_BAND[1]
    assert info["failure"] == task.MISSED_PEG and not info["success"]


def test_coming_down_more_than_a_centimetre_off_fails_for_good(env):
    """Off by 1.2 cm the hole still fits over the peg, but the rule fails it when low; and a
    disc moved onto the axis afterwards stays failed."""
    heights, info = _push_down(env, 0.012, steps=5)  # into the band, above the table
    assert min(heights) < task.SEATED_BAND[1]  # physically over the peg
    assert info["failure"] == task.MISSED_PEG
    to_axis = np.array([-0.06, 0.0, 0.0, 0.0, 0.0, 0.0])  # 3 mm a step
    for _ in range(4):
        _, info = env.step(to_axis, render=False)
    assert task.is_inserted(env.disc_pose()[:3]) and not info["success"]
    assert info["failure"] == task.MISSED_PEG


def test_a_disc_left_high_times_out_high(env):
    env.reset(EpisodeSpec((0.0,) * 6), render=False)
    _, info = env.step(np.zeros(6), render=False)
    assert info["failure"] == task.TIMED_OUT_HIGH and not info["success"]


def test_the_rules_on_their_own():
    low, high = task.LOW_HEIGHT - 0.01, task.LOW_HEIGHT + 0.01
    assert task.early_failure(np.array([0.012, 0.0, low]), False) == task.MISSED_PEG
    assert task.early_failure(np.array([0.03, 0.0, low]), True) == task.STUCK_ON_RIM
    assert task.early_failure(np.array([0.008, 0.0, low]), False) is None
    assert task.early_failure(np.array([0.05, 0.0, high]), False) is None
    assert task.is_inserted(np.array([0.014, 0.0, task.TARGET_HEIGHT]))
    assert not task.is_inserted(np.array([0.016, 0.0, task.TARGET_HEIGHT]))
    assert not task.is_inserted(np.array([0.0, 0.0, task.SEATED_BAND[1]]))
    assert task.failure_reason(np.array([0.0, 0.0, high]), False) == task.TIMED_OUT_HIGH
    assert task.SEATED_BAND[0] <= task.TARGET_HEIGHT < task.SEATED_BAND[1]
    assert task.SEATED_BAND[1] < task.PEG_HEIGHT < RESTING_HEIGHT < task.LOW_HEIGHT


def test_same_spec_twice_renders_identical_images(env):
    spec = task.sample_episode("random", episode_rng(3, 1))
    first = [f[keys.IMAGE] for f in _run_expert(env, spec, render=True)[2][:6]]
    _push_down(env, 0.03)  # an episode that ends pressed onto the peg in between
    again = [f[keys.IMAGE] for f in _run_expert(env, spec, render=True)[2][:6]]
    with DiscInsertionEnv() as fresh:
        fresh_frames = [f[keys.IMAGE] for f in _run_expert(fresh, spec, render=True)[2][:6]]
    assert np.array_equal(np.stack(first), np.stack(again))
    assert np.array_equal(np.stack(first), np.stack(fresh_frames))


def test_placing_the_camera_at_a_recorded_pose_shows_the_recorded_frame(env):
    """What the generation benchmark renders as its floor: the arm posed by IK so the wrist
    camera is where a frame was recorded, hand and disc in view as they were then."""
    spec = EpisodeSpec((0.05, -0.05, 0.0, 0.05, -0.03, 0.1))
    recorded = _run_expert(env, spec, render=True)[2][8]
    env.reset(EpisodeSpec((0.0,) * 6), render=False)
    env.place_camera(recorded[keys.CAMERA_POSE].astype(np.float64))
    replayed = env.observe()
    np.testing.assert_allclose(replayed[keys.CAMERA_POSE], recorded[keys.CAMERA_POSE], atol=1e-5)
    same = np.all(replayed[keys.IMAGE] == recorded[keys.IMAGE], axis=-1)
    assert same.mean() > 0.99  # the moving arm lags its IK target by a millimetre or two


def test_start_offsets_follow_the_original_ranges():
    rng = np.random.default_rng(0)
    offsets = np.array([task.sample_start_offset(rng) for _ in range(2000)])
    assert np.all(np.abs(offsets[:, :2]) <= task.START_XY_RANGE)
    assert np.all(np.abs(offsets[:, 2]) <= task.START_Z_RANGE)
    assert np.all(np.abs(offsets[:, 3:5]) <= task.START_TILT_RANGE)
    assert offsets[:, 5].std() == pytest.approx(task.START_YAW_STD, rel=0.1)
    assert task.sample_episode("none", rng, zero_offset=True).start_offset == (0.0,) * 6


def test_four_distractors_on_the_table_clear_of_the_peg_and_the_arm(env):
    spec = task.sample_episode("random", episode_rng(5, 0))
    assert len(spec.distractors) == task.DISTRACTORS
    for d in spec.distractors:
        clearance = max(d.size)
        assert np.linalg.norm(d.position[:2]) > clearance
        assert np.linalg.norm(np.subtract(d.position[:2], task.ARM_BASE[:2])) > clearance
    env.reset(spec, render=False)
    assert len(env._distractor_bodies) == task.DISTRACTORS
    env.reset(task.sample_episode("none", episode_rng(5, 0)), render=False)
    assert not env._distractor_bodies


def test_target_pixel_lands_on_the_peg_in_the_cropped_image(env):
    env.reset(EpisodeSpec((0.0,) * 6))
    image, mask = env.render_segmentation()
    x, y = env.target_pixel()
    assert image.shape == (env.intrinsics.height, env.intrinsics.width, 3)
    assert mask[int(y), int(x)] == env.peg
    frame = env.frame_intrinsics
    assert frame.height > env.intrinsics.height
    assert frame.focal_pixels == pytest.approx(env.intrinsics.focal_pixels)
    cut = (frame.height - env.intrinsics.height) / frame.height
    assert cut == pytest.approx(task.CROP_FRACTION, abs=0.5 / frame.height)


def test_expert_policy_reads_the_disc_off_the_camera_pose(env):
    obs = env.reset(task.sample_episode("none", episode_rng(2, 4)), render=False)
    recovered = task.disc_position_from_camera(obs[keys.CAMERA_POSE])
    assert np.linalg.norm(recovered - env.disc_pose()[:3]) < 1e-4  # float32 camera pose
    policy = task.DiscExpertPolicy()
    policy.reset()
    assert np.allclose(policy.act(obs), task.expert_action(env.disc_pose()[:3]), atol=1e-3)
