"""Disc insertion with a robot arm (thesis section 9.3): geometry, rules and the expert.

A Franka Panda holds a disc with a centred hole and must put it over a static peg on the
table, seen from a camera on its wrist. The action is the disc's Cartesian velocity, like the
reaching task's camera velocity (``[v(3), r(3)]``, world frame, m/s and Euler rad/s, held for
one 50 ms step). This module is NumPy only, not even importing PyBullet indirectly, so the
expert and the rules run anywhere: the physics is :mod:`lit_attention.sim.bullet_arm`, the
environment :class:`~lit_attention.sim.disc_env.DiscInsertionEnv`.

Numbers marked "original" come from the thesis author's original code (section 2 of
``original-code-facts.md``); the geometry is this project's choice (the thesis figure 9.2
with the dimensions is not legible in the text).
"""

from __future__ import annotations

import numpy as np

from lit_attention import keys
from lit_attention.sim.camera_robot import STEP_SECONDS, CameraIntrinsics, euler_to_matrix
from lit_attention.sim.layout import StartRanges, place_distractors, sample_random_distractor
from lit_attention.sim.layout import sample_start_offset as scene_start_offset
from lit_attention.sim.scenes import EpisodeSpec, PlacedDistractor, SceneSpec

# --- geometry (this project's choice) -----------------------------------------------------
PEG_RADIUS = 0.015
PEG_HEIGHT = 0.04
"""The peg stands on the table top (z = 0) at the origin."""
SUCCESS_XY = 0.015
"""Success: the disc centre within 1.5 cm of the peg axis in xy (original code section 2)."""
HOLE_RADIUS = PEG_RADIUS + SUCCESS_XY
"""The hole's clearance around the peg is the success tolerance, so 1.5 cm off the axis is
also the most the disc can physically be once it is over the peg."""
DISC_RADIUS = 0.04
"""Outer radius: the Panda's fingers open 4 cm each, so they just close on the rim."""
DISC_THICKNESS = 0.01
RING_BOXES = 16
"""Boxes of the disc's collision ring; its hole is a 16-gon whose inradius is the hole's."""
PEG_RGBA, DISC_RGBA = (0.1, 0.65, 0.15, 1.0), (0.95, 0.8, 0.1, 1.0)  # green peg, yellow disc
ARM_BASE = (-0.5, 0.0, 0.0)
"""The Panda's base on the table, 50 cm behind the peg: the peg is mid-reach."""
REST_POSE = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, np.pi / 4)
"""Joint angles each reset starts IK from (elbow up, hand down): picks the arm's branch."""
CAMERA_MOUNT = np.array([0.12, 0.0, 0.12])
"""Wrist camera position in the disc frame: 12 cm ahead of the fingers (away from the arm),
12 cm up towards the wrist, so neither the hand nor the arm hides the peg."""
CAMERA_AIM = np.array([0.0, 0.0, -0.12])
"""The point on the disc's axis, 12 cm below it, that the camera looks at."""
CROP_FRACTION = 95 / 480
"""The original wrist images lost their bottom 95 of 480 rows to shadow artefacts (original
code section 2). Here the camera renders a taller frame and the same fraction is cut off, so
the stored image keeps the requested size and square pixels; the cut rows show the hand."""

# --- the task (original code section 2 unless marked) --------------------------------------
TARGET_HEIGHT = 0.02
"""The expert's end point and attention pixel: 2 cm above the peg base (thesis 9.3)."""
SEATED_BAND = (0.0, 0.03)
"""Success heights of the disc centre above the peg base (original code section 2: 0.60 <=
z < 0.63, a 3 cm band); its top is 1 cm below the peg's top here, so the disc is on the peg."""
LOW_HEIGHT = 0.05
"""Below this the disc counts as low (original code section 2: z < 0.65, 2 cm above the
band); a disc resting on the peg's top (centre 4.5 cm up) is low."""
EARLY_FAILURE_XY = 0.01
"""A low disc more than 1 cm off the axis has failed for good (original code section 2)."""
START_XY_RANGE = 0.15  # x, y ~ U(-0.15, 0.15) m (original code section 2)
START_Z_RANGE = 0.05  # z ~ U(-0.05, 0.05) m (original code section 2)
START_TILT_RANGE = np.pi / 30  # roll, pitch ~ U(-pi/30, pi/30) (original code section 2)
START_YAW_STD = np.pi / 20  # yaw ~ N(0, pi/20) (original code section 2)
START_HEIGHT = 0.37
"""Nominal start: the disc level this far above the reach point (this project's choice,
tuned so the expert needs about the original 33 steps)."""
REACH_HEIGHT = 0.06
"""The reach point is this far above the end point: the disc's bottom 3.5 cm over the peg."""
SPEED_SCALE = 0.5  # expert velocities slowed x0.5 (original code section 2)
REDUCE_FACTORS = (1.25, 2.0)  # reduce factors of the two waypoints (original code section 2)
CRUISE_SPEED = 1.0
"""The reaching expert's far-away speed (m/s) that the scale and factors slow down."""
SLOWDOWN_DIVISOR = 3.0
"""Near a waypoint a step covers a third of what is left, as in the reaching expert."""
INSERT_REGION = 0.008
"""The disc is in the insertion phase when within 8 mm of the axis and no more than this
above the reach point; below the 1 cm early-failure offset."""
ARRIVAL_TOLERANCE = 0.002  # 2 mm, as the reaching expert (original code section 1)
EPISODE_STEPS = 33  # evaluation steps, the mean demonstration length (original code section 2)
DEMONSTRATIONS = 39  # per dataset, about 1,280 images (original code section 2)
DISTRACTORS = 4  # on the table when the episode asks for them (original code section 2)
MAX_LAG = 0.005
"""Anti-windup: a component of the commanded disc position that is already this far (5 mm)
ahead of the real one is not pushed further, so a disc blocked by the peg or the table is
pressed with a bounded error. 3 times the expert's largest tracking lag, so free motion is
never held back."""
MAX_ANGLE_LAG = 0.05  # rad (3 degrees), the same for the commanded orientation
MISSED_PEG, STUCK_ON_RIM, TIMED_OUT_HIGH = "missed the peg", "stuck on the rim", "timed out high"

DISC_SCENE = SceneSpec(
    "disc_insertion",
    "cylinder",
    (2 * PEG_RADIUS, 2 * PEG_RADIUS, PEG_HEIGHT),
    ((25, 165, 40), (240, 240, 240), (20, 20, 20)),
    (150, 110, 70),
    "wood",
    (),  # the disc task's distractors are random (original code section 2)
)
"""The table and the peg (as the "target"); no fixed distractors. Its reaching-task
methods (``target_point``, ``base_pose``) do not apply; see :data:`TARGET_POINT`."""
TARGET_POINT = np.array([0.0, 0.0, TARGET_HEIGHT])
REACH_POINT = TARGET_POINT + np.array([0.0, 0.0, REACH_HEIGHT])
NOMINAL_START = np.concatenate([REACH_POINT + [0.0, 0.0, START_HEIGHT], np.zeros(3)])
"""Disc pose ``[x, y, z, roll, pitch, yaw]`` before the start offset: level, over the peg."""


START = StartRanges(START_XY_RANGE, START_Z_RANGE, START_TILT_RANGE, START_YAW_STD)


def sample_start_offset(rng: np.random.Generator) -> tuple[float, ...]:
    """Start offset ``[dx, dy, dz, droll, dpitch, dyaw]`` of the disc from its nominal pose."""
    return scene_start_offset(rng, START)


def sample_episode(mode: str, rng: np.random.Generator, zero_offset: bool = False) -> EpisodeSpec:
    """A start offset and, for ``mode`` ``random``, four random distractors (drawn like the
    reaching task's random ones), placed clear of the peg and of the arm's base."""
    offset = (0.0,) * 6 if zero_offset else sample_start_offset(rng)
    if mode == "none":
        return EpisodeSpec(offset)
    return EpisodeSpec(offset, random_distractors(rng))


def random_distractors(rng: np.random.Generator) -> tuple[PlacedDistractor, ...]:
    """Four random distractors on the table, clear of the peg and of the arm's base."""
    chosen = [sample_random_distractor(rng) for _ in range(DISTRACTORS)]
    return place_distractors(chosen, DISC_SCENE, rng, (ARM_BASE[:2],))


# --- judging --------------------------------------------------------------------------------
def is_inserted(disc_position: np.ndarray, tolerance: float = SUCCESS_XY) -> bool:
    """The success rule: centre near the axis and in the seated band."""
    offset = float(np.linalg.norm(disc_position[:2] - TARGET_POINT[:2]))
    return bool(offset <= tolerance and SEATED_BAND[0] <= disc_position[2] < SEATED_BAND[1])


def early_failure(disc_position: np.ndarray, on_peg_top: bool) -> str | None:
    """The reason a low disc more than 1 cm off the axis has failed, else ``None``."""
    offset = float(np.linalg.norm(disc_position[:2] - TARGET_POINT[:2]))
    if disc_position[2] >= LOW_HEIGHT or offset <= EARLY_FAILURE_XY:
        return None
    return STUCK_ON_RIM if on_peg_top else MISSED_PEG


def failure_reason(disc_position: np.ndarray, on_peg_top: bool) -> str:
    """Why a disc that is not inserted (and did not fail early) would fail if time ran out."""
    if on_peg_top:
        return STUCK_ON_RIM
    return TIMED_OUT_HIGH if disc_position[2] >= SEATED_BAND[1] else MISSED_PEG


# --- the expert -------------------------------------------------------------------------------
def expert_action(disc_position: np.ndarray) -> np.ndarray:
    """The expert's ``[v(3), r(3)]`` label: to the reach point over the peg, then down to the
    end point 2 cm above the peg base (thesis 9.3), through the environment's IK.

    Interpretation of the original "x0.5 with reduce factors [1.25, 2]": the reaching
    expert's far-away speed (1 m/s) is halved and divided by 1.25 on the way to the reach
    point (2 cm a step) and by 2 on the way down (1.25 cm a step, slow enough that the disc
    slides over the peg). Near each waypoint a step covers a third of what is left, as in the
    reaching expert (a continuous switch: where that is slower than the cruise). The phase is
    read off the pose, so any state has a label (DAgger): the insertion phase is the thin
    cylinder over the peg. The rotation label is zero (original): the start tilt stays.
    """
    position = np.asarray(disc_position, dtype=np.float64)
    inserting = bool(is_inserting(position))
    goal = TARGET_POINT if inserting else REACH_POINT
    cruise = CRUISE_SPEED * SPEED_SCALE / REDUCE_FACTORS[int(inserting)]
    delta = goal - position
    distance = float(np.linalg.norm(delta))
    if inserting and distance <= ARRIVAL_TOLERANCE:
        return np.zeros(6)
    speed = min(cruise, distance / (SLOWDOWN_DIVISOR * STEP_SECONDS))
    return np.concatenate([delta / max(distance, 1e-12) * speed, np.zeros(3)])


def disc_position_from_camera(camera_pose: np.ndarray) -> np.ndarray:
    """The disc centre implied by a wrist camera pose (the camera is fixed to the hand)."""
    pose = np.asarray(camera_pose, dtype=np.float64)
    return pose[:3] - euler_to_matrix(pose[3:]) @ (camera_in_disc().T @ CAMERA_MOUNT)


def in_descent(camera_poses: np.ndarray) -> np.ndarray:
    """Which frames (wrist camera poses ``(N, 6)``) the expert labels as the insertion: the
    disc over the peg, below the reach point (the final approach of this task)."""
    discs = np.array([disc_position_from_camera(pose) for pose in np.asarray(camera_poses)])
    return is_inserting(discs.reshape(-1, 3))


def is_inserting(disc_positions: np.ndarray) -> np.ndarray:
    """The expert's insertion phase for disc centres ``(..., 3)``: the thin cylinder over the
    peg below the reach point."""
    offsets = np.linalg.norm(disc_positions[..., :2] - REACH_POINT[:2], axis=-1)
    return (offsets <= INSERT_REGION) & (disc_positions[..., 2] <= REACH_POINT[2] + INSERT_REGION)


class DiscExpertPolicy:
    """The expert as a policy: the label at the disc pose implied by the observed camera."""

    def reset(self) -> None:
        pass

    def act(self, observation: dict) -> np.ndarray:
        return expert_action(disc_position_from_camera(observation[keys.CAMERA_POSE]))


def camera_in_disc() -> np.ndarray:
    """Camera axes (OpenGL: x right, y up, z backwards) in the disc frame; the image's up is
    the disc's x, away from the arm."""
    backwards = CAMERA_MOUNT - CAMERA_AIM
    z = backwards / np.linalg.norm(backwards)
    up = np.array([1.0, 0.0, 0.0])
    y = up - (up @ z) * z
    y /= np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


def frame_intrinsics(intrinsics: CameraIntrinsics) -> CameraIntrinsics:
    """The taller frame the camera renders: :data:`CROP_FRACTION` more rows at the same focal
    length, of which the top ``intrinsics.height`` rows are kept (their pixel coordinates do
    not change, so the frame's projection is the stored image's)."""
    height = round(intrinsics.height / (1.0 - CROP_FRACTION))
    fov = np.degrees(2.0 * np.arctan(0.5 * height / intrinsics.focal_pixels))
    return CameraIntrinsics(intrinsics.width, height, float(fov), intrinsics.near, intrinsics.far)
