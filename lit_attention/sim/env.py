"""Closed-loop episode API shared by the demonstrator and by rollouts.

``env.reset(spec)`` rebuilds the episode's distractors and puts the camera at its start pose;
``env.step(action)`` teleports the camera by one 50 ms step and renders the next observation.
Observations are dicts keyed by :mod:`lit_attention.keys`: the uint8 image plus the privileged
target pixel and relative pose (only hard-attention and relative baselines may read those), and
with ``segmentation`` the target's pixels. An evaluation-only perturbation
(:mod:`lit_attention.sim.perturb`) changes what is rendered, never the episode itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lit_attention import keys
from lit_attention.sim.bullet import BulletWorld, box_mesh, prism_mesh, sphere_mesh
from lit_attention.sim.camera_robot import CameraIntrinsics, CameraRobot
from lit_attention.sim.perturb import REACHING, Perturbation, rendering_intrinsics
from lit_attention.sim.perturb_env import EnvPerturbation
from lit_attention.sim.scenes import (
    FLOOR_Z,
    TABLE_SIZE,
    TARGET_EULER,
    EpisodeSpec,
    PlacedDistractor,
    SceneSpec,
    TargetPlacement,
    get_scene,
)
from lit_attention.sim.textures import TEXTURES, floor_texture, table_texture, target_texture

SUCCESS_DISTANCE = 0.03
"""An episode succeeds when the final distance to the target point is below 3 cm (thesis)."""
EPISODE_STEPS = 29
"""Rollout length for Scenes 1-5: the mean number of expert steps to the target (thesis)."""

_MESH_SEGMENTS = {"cylinder": (32, 1.0), "cone": (32, 0.0), "hexagonal_prism": (6, 1.0)}


class ReachingEnv:
    """A PyBullet reaching scene seen through the kinematic camera robot."""

    def __init__(
        self,
        scene: str | SceneSpec,
        intrinsics: CameraIntrinsics | None = None,
        supersample: int = 1,
        success_distance: float = SUCCESS_DISTANCE,
        textures: str = TEXTURES[0],
        perturbation: Perturbation | None = None,
        segmentation: bool = False,
    ):
        self.success_distance = success_distance
        self.textures = textures
        self.scene = get_scene(scene) if isinstance(scene, str) else scene
        self.intrinsics = intrinsics or CameraIntrinsics()
        self.perturbation = perturbation
        self.segmentation = segmentation  # observations carry keys.TARGET_MASK
        rendering = rendering_intrinsics(self.intrinsics, perturbation, REACHING)
        self.world = BulletWorld(rendering, supersample=supersample)
        self._perturber = EnvPerturbation(
            perturbation, REACHING, self.world, self.scene, self.textures
        )
        base = self.scene.base_pose()
        self.camera = CameraRobot(base[:3], base[3:])
        self.target_body = self._build_static_scene()
        self.target: TargetPlacement | None = None  # the episode's placement (None: fixed)
        self._distractor_bodies: list[int] = []
        self.steps = 0

    # --- scene --------------------------------------------------------------------------
    def _build_static_scene(self) -> int:
        world = self.world
        floor = world.load_texture(floor_texture())
        self.floor_body = world.add_box((6.0, 6.0, 0.02), (0.0, 0.0, FLOOR_Z - 0.01), texture=floor)
        table = world.load_texture(table_texture(self.scene, textures=self.textures))
        self.table_body = world.add_box(TABLE_SIZE, (0.0, 0.0, -TABLE_SIZE[2] / 2), texture=table)
        image = target_texture(self.scene, textures=self.textures)
        texture = world.load_texture(self._perturber.target_texture(image))
        decoy = self._perturber.decoy_texture(image)
        self._decoy_texture = None if decoy is None else world.load_texture(decoy)
        return self._add_shape(
            self.scene.target_shape,
            self.scene.target_size,
            self.scene.target_centre(),
            0.0,
            texture=texture,
        )

    def _add_shape(self, shape, size, position, yaw, rgba=(1, 1, 1, 1), texture=None) -> int:
        if shape in ("cube", "cuboid"):
            if texture is None:
                return self.world.add_box(size, position, yaw, rgba)
            return self.world.add_mesh(box_mesh(size), position, yaw, rgba, texture)
        if shape == "sphere":
            if texture is None:
                return self.world.add_sphere(size[0], position, yaw, rgba)
            return self.world.add_mesh(sphere_mesh(size[0]), position, yaw, rgba, texture)
        segments, top_scale = _MESH_SEGMENTS[shape]
        mesh = prism_mesh(segments, size, top_scale)
        return self.world.add_mesh(mesh, position, yaw, rgba, texture)

    def _place_distractors(
        self, distractors: tuple[PlacedDistractor, ...], decoy: PlacedDistractor | None = None
    ) -> None:
        for body in self._distractor_bodies:
            self.world.remove(body)
        self._distractor_bodies = [
            self._add_shape(d.shape, d.size, d.position, d.yaw, rgba=(*d.colour, 1.0))
            for d in distractors
        ]
        if decoy is not None:  # textured like the target
            body = self._add_shape(
                decoy.shape, decoy.size, decoy.position, decoy.yaw, texture=self._decoy_texture
            )
            self._distractor_bodies.append(body)

    # --- episode API --------------------------------------------------------------------
    @property
    def target_centre(self) -> np.ndarray:
        """The target object's centre in this episode."""
        return self.scene.target_centre(self.target)

    @property
    def target_point(self) -> np.ndarray:
        """The expert's goal in this episode: 5 cm above the target's centre."""
        return self.scene.target_point(self.target)

    def distance(self) -> float:
        """Distance from the camera to the target point (m)."""
        return float(np.linalg.norm(self.target_point - self.camera.position))

    def reset(self, spec: EpisodeSpec, render: bool = True) -> dict[str, Any]:
        """Start an episode: place its target and distractors (as the perturbation changes
        them), and the camera at the target's base pose + offset."""
        if spec.target != self.target:
            yaw = 0.0 if spec.target is None else spec.target.yaw
            self.world.move(self.target_body, self.scene.target_centre(spec.target), yaw)
            self.target = spec.target
        spec = self._perturber.begin(spec, self.table_body, self.floor_body)
        self._place_distractors(spec.distractors, self._perturber.decoy(spec))
        start = self.scene.base_pose(spec.target) + np.asarray(spec.start_offset, dtype=np.float64)
        self.camera.teleport(start[:3], start[3:])
        self.steps = 0
        return self.observe(render)

    def place_camera(self, pose: np.ndarray) -> None:
        """Put the camera at a recorded pose ``[x, y, z, roll, pitch, yaw]`` (the scene a
        stored frame shows, for replaying it)."""
        self.camera.teleport(np.asarray(pose[:3]), np.asarray(pose[3:]))

    def step(self, action: np.ndarray, render: bool = True) -> tuple[dict[str, Any], dict]:
        """Apply one action for 50 ms; returns the next observation and ``info``: the distance
        to the target point, the step count and ``success`` (within the success distance)."""
        self.camera.apply(action)
        self.steps += 1
        distance = self.distance()
        success = distance < self.success_distance
        return self.observe(render), {"distance": distance, "step": self.steps, "success": success}

    def observe(self, render: bool = True) -> dict[str, Any]:
        """The current observation; ``render=False`` skips the image (labels only)."""
        relative = self.camera.relative_pose(self.target_centre, TARGET_EULER)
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
        """The image and, with ``segmentation``, the target's pixels from the same render."""
        camera = self._perturber.camera(self.camera)
        if not self.segmentation:
            return {keys.IMAGE: self._perturber.image(self.world.render(camera), self.steps)}
        image, mask = self.world.render(camera, segmentation=True)
        image = self._perturber.image(image, self.steps)
        return {keys.IMAGE: image, keys.TARGET_MASK: mask == self.target_body}

    def target_pixel(self) -> np.ndarray:
        """Projection of the target object's centre into the current image, ``(x, y)``: by
        the camera that renders it (a perturbed mount or field of view moves it along)."""
        camera = self._perturber.camera(self.camera)
        return self.world.intrinsics.project(camera.to_camera_frame(self.target_centre))

    def render_segmentation(self) -> tuple[np.ndarray, np.ndarray]:
        """Image (before any image factor) and body-id mask of the current view (for checks
        and visualisations)."""
        return self.world.render(self._perturber.camera(self.camera), segmentation=True)

    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> ReachingEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
