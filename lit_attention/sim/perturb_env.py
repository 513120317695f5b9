"""A perturbation at work in one environment: what both task kinds' environments ask of it.

The environment builds its world with :func:`~.perturb.rendering_intrinsics`, then hands the
world to an :class:`EnvPerturbation`, which sets the light once, perturbs each episode's spec
and textures at ``reset``, names the camera that renders and finishes each image. Without a
perturbation every method hands back what it was given, so the environment renders exactly as
it does unperturbed.
"""

from __future__ import annotations

import numpy as np

from lit_attention.sim.bullet import BulletWorld
from lit_attention.sim.camera_robot import CameraRobot
from lit_attention.sim.image_noise import perturb_image
from lit_attention.sim.perturb import (
    Perturbation,
    camera_mount,
    check_offered,
    episode_key,
    lighting,
    setting,
)
from lit_attention.sim.perturb_scene import (
    decoy_placement,
    hue_shifted,
    perturb_episode,
    table_and_floor,
    table_variant,
)
from lit_attention.sim.scenes import EpisodeSpec, PlacedDistractor, SceneSpec
from lit_attention.sim.textures import TEXTURES


class EnvPerturbation:
    """One perturbation (or none) applied to one environment's world, episode by episode."""

    def __init__(
        self,
        perturbation: Perturbation | None,
        task_kind: str,
        world: BulletWorld,
        scene: SceneSpec,
        textures: str = TEXTURES[0],
        keep_clear: tuple[tuple[float, float], ...] = (),
    ):
        if perturbation is not None:
            check_offered(perturbation, task_kind)
        self.perturbation = perturbation
        self.kind = task_kind
        self.world = world
        self.scene = scene
        self.textures = textures
        self.keep_clear = keep_clear
        world.lighting = lighting(perturbation, task_kind)
        self.mount = camera_mount(perturbation, task_kind)
        self.key = 0  # the episode's (perturb.episode_key)
        self._table_textures: dict[int, tuple[int, int]] = {}  # variant -> texture ids
        self._variant: int | None = None  # the table variant the world shows

    def setting(self, factor: str):
        """The setting of ``factor`` this perturbation applies (``None``: it does not)."""
        return setting(self.perturbation, self.kind, factor)

    # --- built once --------------------------------------------------------------------------
    def target_texture(self, image: np.ndarray) -> np.ndarray:
        """The target's texture, its hue turned by ``target_hue``."""
        shift = self.setting("target_hue")
        return image if shift is None else hue_shifted(image, shift)

    def decoy_texture(self, target_image: np.ndarray) -> np.ndarray | None:
        """The decoy's texture (the unperturbed target's, turned less with strength)."""
        shift = self.setting("decoy")
        return None if shift is None else hue_shifted(target_image, shift)

    # --- per episode -------------------------------------------------------------------------
    def begin(self, spec: EpisodeSpec, table_body: int, floor_body: int) -> EpisodeSpec:
        """Start the episode ``spec``: retexture the table and the floor, and return the spec
        to build (its distractors perturbed; its start offset and target unchanged)."""
        if self.perturbation is None:
            return spec
        self.key = episode_key(spec)
        variant = table_variant(self.perturbation, self.kind, self.key)
        if variant is not None and variant != self._variant:
            table, floor = self._table_texture(variant)
            self.world.set_texture(table_body, table)
            self.world.set_texture(floor_body, floor)
            self._variant = variant
        keep = self.keep_clear
        return perturb_episode(self.perturbation, self.kind, spec, self.scene, self.key, keep)

    def decoy(self, spec: EpisodeSpec) -> PlacedDistractor | None:
        """Where the episode's decoy stands (``spec`` as :meth:`begin` returned it)."""
        return decoy_placement(self.perturbation, self.kind, spec, self.scene, self.key)

    def _table_texture(self, variant: int) -> tuple[int, int]:
        if variant not in self._table_textures:
            style = self.setting("table_texture")
            seed = self.perturbation.seed
            images = table_and_floor(self.scene, style, seed, variant, self.textures)
            self._table_textures[variant] = tuple(self.world.load_texture(i) for i in images)
        return self._table_textures[variant]

    # --- per frame ---------------------------------------------------------------------------
    def camera(self, camera: CameraRobot) -> CameraRobot:
        """The camera that renders: the robot's, through the mounting error if there is one
        (the robot's pose, and so the expert and the relative pose, stay unchanged)."""
        return camera if self.mount is None else camera.mounted(*self.mount)

    def image(self, image: np.ndarray, step: int) -> np.ndarray:
        """The stored image of frame ``step`` under the image factors."""
        if self.perturbation is None:
            return image
        return perturb_image(image, self.perturbation, self.kind, self.key, step)
