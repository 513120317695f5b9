"""The disc insertion environment: :class:`ReachingEnv`'s episode API over a physical arm.

``env.reset(spec)`` places the episode's distractors and puts the arm so the disc is at the
nominal start pose plus the spec's offset; ``env.step(action)`` moves the commanded disc pose
by one 50 ms step of ``action`` (world-frame velocity and Euler rates), solves IK once and
simulates 50 ms of joint position control, then renders the wrist camera. Observations have
the reaching environment's keys, dtypes and shapes; ``info`` adds the verdict's reason.
The task's numbers and rules live in :mod:`lit_attention.sim.disc_insertion`; an
evaluation-only perturbation (:mod:`lit_attention.sim.perturb`) changes what is rendered.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lit_attention import keys
from lit_attention.sim import disc_insertion as task
from lit_attention.sim.bullet import BulletWorld, prism_mesh
from lit_attention.sim.bullet_arm import (
    PandaArm,
    Ring,
    add_static_box,
    add_static_cylinder,
    touching,
)
from lit_attention.sim.camera_robot import (
    CameraIntrinsics,
    CameraRobot,
    euler_to_matrix,
    matrix_to_euler,
    wrap_angle,
)
from lit_attention.sim.expert import MAX_NOISE, MAX_STEPS, Demonstration, perturbed
from lit_attention.sim.perturb import DISC_INSERTION, Perturbation, rendering_intrinsics
from lit_attention.sim.perturb_env import EnvPerturbation
from lit_attention.sim.scenes import (
    FLOOR_Z,
    TABLE_SIZE,
    TARGET_EULER,
    EpisodeSpec,
    PlacedDistractor,
)
from lit_attention.sim.textures import floor_texture, table_texture

_PRISMS = {"cylinder": (32, 1.0), "cone": (32, 0.0)}  # segments, top scale (as ReachingEnv)
FLOOR_SIZE = (6.0, 6.0, 0.02)
"""The reaching scenes' tiled floor, a table's height below the top (m)."""


class DiscInsertionEnv:
    """A Panda inserting a disc onto a peg, seen from its wrist camera."""

    def __init__(
        self,
        intrinsics: CameraIntrinsics | None = None,
        supersample: int = 1,
        success_distance: float = task.SUCCESS_XY,
        perturbation: Perturbation | None = None,
        segmentation: bool = False,
    ):
        self.success_distance = success_distance
        self.scene = task.DISC_SCENE
        self.intrinsics = intrinsics or CameraIntrinsics()
        self.perturbation = perturbation
        self.segmentation = segmentation  # observations carry keys.TARGET_MASK (the peg's)
        rendering = rendering_intrinsics(self.intrinsics, perturbation, DISC_INSERTION)
        self.frame_intrinsics = task.frame_intrinsics(rendering)
        self.world = BulletWorld(self.frame_intrinsics, supersample=supersample)
        keep_clear = (tuple(task.ARM_BASE[:2]),)  # as the task's own random distractors
        self._perturber = EnvPerturbation(
            perturbation, DISC_INSERTION, self.world, self.scene, keep_clear=keep_clear
        )
        self.camera = CameraRobot(np.zeros(3), np.zeros(3))
        self.peg = self._build_static_scene()
        ring = Ring(task.HOLE_RADIUS, task.DISC_RADIUS, task.DISC_THICKNESS, task.RING_BOXES)
        self.arm = PandaArm(self.world, task.ARM_BASE, ring, task.DISC_RGBA, task.DISC_RADIUS)
        self._distractor_bodies: list[int] = []
        self._command = task.NOMINAL_START.copy()
        self._failure: str | None = None
        self.steps = 0

    # --- scene --------------------------------------------------------------------------
    def _build_static_scene(self) -> int:
        world = self.world
        floor = world.load_texture(floor_texture())
        floor_centre = (0.0, 0.0, FLOOR_Z - FLOOR_SIZE[2] / 2)
        self.floor_body = world.add_box(FLOOR_SIZE, floor_centre, texture=floor)
        table = world.load_texture(table_texture(self.scene))
        table_centre = (0.0, 0.0, -TABLE_SIZE[2] / 2)
        self.table_body = add_static_box(world, TABLE_SIZE, table_centre, texture=table)
        peg_centre = (*task.TARGET_POINT[:2], task.PEG_HEIGHT / 2)
        return add_static_cylinder(
            world, task.PEG_RADIUS, task.PEG_HEIGHT, peg_centre, rgba=task.PEG_RGBA
        )

    def _add_distractor(self, d: PlacedDistractor) -> int:
        """Visual-only, like the reaching scenes' distractors: nothing collides with them."""
        rgba = (*d.colour, 1.0)
        if d.shape in ("cube", "cuboid"):
            return self.world.add_box(d.size, d.position, d.yaw, rgba)
        if d.shape == "sphere":
            return self.world.add_sphere(d.size[0], d.position, d.yaw, rgba)
        segments, top_scale = _PRISMS[d.shape]
        return self.world.add_mesh(prism_mesh(segments, d.size, top_scale), d.position, d.yaw, rgba)

    def _place_distractors(self, distractors: tuple[PlacedDistractor, ...]) -> None:
        for body in self._distractor_bodies:
            self.world.remove(body)
        self._distractor_bodies = [self._add_distractor(d) for d in distractors]

    # --- state --------------------------------------------------------------------------
    @property
    def target_point(self) -> np.ndarray:
        """The expert's end point, 2 cm above the peg base (also the attention point)."""
        return task.TARGET_POINT

    def disc_pose(self) -> np.ndarray:
        """The disc body's pose ``[x, y, z, roll, pitch, yaw]`` (world frame)."""
        position, rotation = self.arm.disc_pose()
        return np.concatenate([position, matrix_to_euler(rotation)])

    def distance(self) -> float:
        """Distance from the disc centre to the target point (m)."""
        return float(np.linalg.norm(self.target_point - self.arm.disc_pose()[0]))

    def _on_peg_top(self) -> bool:
        """Touching the peg while too far off the axis to be around it: resting on its top."""
        position = self.arm.disc_pose()[0]
        offset = float(np.linalg.norm(position[:2] - self.target_point[:2]))
        return offset > task.HOLE_RADIUS - task.PEG_RADIUS and touching(
            self.world, self.arm.disc, self.peg
        )

    def success(self) -> bool:
        """Inserted now, and never failed early on the way."""
        position = self.arm.disc_pose()[0]
        return self._failure is None and task.is_inserted(position, self.success_distance)

    def failure(self) -> str | None:
        """Why the episode would count as failed if it ended now; ``None`` on success."""
        if self.success():
            return None
        if self._failure is not None:
            return self._failure
        return task.failure_reason(self.arm.disc_pose()[0], self._on_peg_top())

    # --- episode API --------------------------------------------------------------------
    def reset(self, spec: EpisodeSpec, render: bool = True) -> dict[str, Any]:
        """Start an episode: its distractors (as the perturbation changes them), and the arm
        holding the disc at the start."""
        spec = self._perturber.begin(spec, self.table_body, self.floor_body)
        self._place_distractors(spec.distractors)
        start = task.NOMINAL_START + np.asarray(spec.start_offset, dtype=np.float64)
        self.arm.reset(start[:3], euler_to_matrix(start[3:]), task.REST_POSE)
        self._command = self.disc_pose()
        self._failure = None
        self.steps = 0
        return self.observe(render)

    def place_camera(self, pose: np.ndarray) -> None:
        """Pose the arm (by IK, at rest) so that its wrist camera is at a recorded pose
        ``[x, y, z, roll, pitch, yaw]``: the scene a stored frame shows, hand and disc
        included, for replaying it."""
        pose = np.asarray(pose, dtype=np.float64)
        disc_rotation = euler_to_matrix(pose[3:]) @ task.camera_in_disc().T
        disc_position = pose[:3] - disc_rotation @ task.CAMERA_MOUNT
        self.arm.reset(disc_position, disc_rotation, task.REST_POSE)
        self._update_camera()

    def step(self, action: np.ndarray, render: bool = True) -> tuple[dict[str, Any], dict]:
        """Apply one action for 50 ms; ``info`` has the distance to the target point, the step
        count, ``success`` and ``failure`` (the reason it would fail now, else ``None``)."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (6,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 6 finite numbers [v(3), r(3)], got {action!r}")
        self._command = self._command + self._unblocked(self.camera.dt * action)
        rotation = euler_to_matrix(self._command[3:])
        self.arm.move_towards(self._command[:3], rotation, self.camera.dt)
        self.steps += 1
        if not self.success():
            on_top = self._on_peg_top()
            if self._failure is None:
                self._failure = task.early_failure(self.arm.disc_pose()[0], on_top)
            elif self._failure == task.MISSED_PEG and on_top:  # came to rest on the peg's top
                self._failure = task.STUCK_ON_RIM
        info = {
            "distance": self.distance(),
            "step": self.steps,
            "success": self.success(),
            "failure": self.failure(),
        }
        return self.observe(render), info

    def _unblocked(self, increment: np.ndarray) -> np.ndarray:
        """Anti-windup: a pose component the disc already lags behind by more than
        :data:`~task.MAX_LAG` (blocked by the peg or the table) is not pushed further, so the
        arm presses with a bounded error. The command never moves towards the real pose by
        itself: a disc pushed aside by a contact is pulled back, not followed."""
        lag = self._command - self.disc_pose()
        lag[3:] = wrap_angle(lag[3:])
        limit = np.repeat([task.MAX_LAG, task.MAX_ANGLE_LAG], 3)
        blocked = (np.abs(lag) >= limit) & (lag * increment > 0)
        return np.where(blocked, 0.0, increment)

    def _update_camera(self) -> None:
        position, rotation = self.arm.held_frame()
        self.camera.teleport(
            position + rotation @ task.CAMERA_MOUNT,
            matrix_to_euler(rotation @ task.camera_in_disc()),
        )

    def observe(self, render: bool = True) -> dict[str, Any]:
        """The current observation; ``render=False`` skips the image (labels only)."""
        self._update_camera()
        relative = self.camera.relative_pose(self.target_point, TARGET_EULER)
        obs: dict[str, Any] = {
            keys.TARGET_PIXEL: self.target_pixel().astype(np.float32),
            keys.RELATIVE_POSE: relative.astype(np.float32),
            keys.CAMERA_POSE: self.camera.pose.astype(np.float32),
            keys.TARGET_POINT: self.target_point.astype(np.float32),
        }
        if render:
            obs.update(self._render())
        return obs

    def _render(self) -> dict[str, np.ndarray]:
        """The image and, with ``segmentation``, the peg's pixels from the same render."""
        camera = self._perturber.camera(self.camera)
        if not self.segmentation:
            image = self._crop(self.world.render(camera))
            return {keys.IMAGE: self._perturber.image(image, self.steps)}
        image, mask = (self._crop(a) for a in self.world.render(camera, segmentation=True))
        image = self._perturber.image(image, self.steps)
        return {keys.IMAGE: image, keys.TARGET_MASK: mask == self.peg}

    def _crop(self, frame: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(frame[: self.intrinsics.height])

    def target_pixel(self) -> np.ndarray:
        """Projection of the target point into the current (cropped) image, ``(x, y)``, by the
        camera that renders it (a perturbed mount or field of view moves it along)."""
        points = self._perturber.camera(self.camera).to_camera_frame(self.target_point)
        return self.frame_intrinsics.project(points)

    def render_segmentation(self) -> tuple[np.ndarray, np.ndarray]:
        """Image (before any image factor) and body-id mask of the current view (for checks
        and visualisations)."""
        self._update_camera()
        image, mask = self.world.render(self._perturber.camera(self.camera), segmentation=True)
        return self._crop(image), self._crop(mask)

    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> DiscInsertionEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def demonstrate_insertion(
    env: DiscInsertionEnv,
    spec: EpisodeSpec,
    noise: float = 0.0,
    noise_rng: np.random.Generator | None = None,
) -> Demonstration:
    """The expert's demonstration of ``spec``: every frame labelled with
    :func:`~task.expert_action` at the disc's pose, the arm executing the label perturbed by
    the DART ``noise``, until the expert is done (the disc seated at the end point), then the
    arrival frame with a zero label. No backtrack: 39 demonstrations made about 1,280 frames
    in the original, about its 33 evaluation steps each."""
    if not 0.0 <= noise <= MAX_NOISE:
        raise ValueError(f"expert noise must be in 0..{MAX_NOISE:g}, got {noise}")
    demo = Demonstration()
    obs = env.reset(spec)
    for _ in range(MAX_STEPS):
        label = task.expert_action(env.disc_pose()[:3])
        if not label.any():  # arrived
            break
        demo.samples.append({**obs, keys.ACTION: label, keys.IS_BACKTRACK: False})
        obs, _ = env.step(perturbed(label, noise, noise_rng))
    else:
        raise RuntimeError(f"the disc expert did not arrive within {MAX_STEPS} steps")
    demo.steps_to_arrival = len(demo.samples)
    demo.samples.append({**obs, keys.ACTION: np.zeros(6), keys.IS_BACKTRACK: False})
    return demo
