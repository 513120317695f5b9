"""Evaluation-only perturbations: named, seeded changes to what the camera sees.

A closed-loop evaluation may run its test episodes under one :class:`Perturbation` (a factor
at a strength), built into the environment by ``make_env(task, perturbation)``. The start
offset, the target's place, the camera robot's pose and the success rule are never touched,
so the results pair episode by episode with the unperturbed run: only the light, the table,
the distractors, the target's look, the camera that renders or the image change. No dataset is
generated under one. A :class:`Perturbation` is three plain fields, so it travels to rollout
workers, which rebuild every concrete setting from it: the light, the mount and the field of
view here, the episode's scene in :mod:`.perturb_scene`, the image in :mod:`.image_noise`.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, replace
from numbers import Integral
from typing import Any

import cv2
import numpy as np

from lit_attention.sim.camera_robot import CameraIntrinsics
from lit_attention.sim.lighting import LIGHT_DIRECTION, Lighting
from lit_attention.sim.scenes import EpisodeSpec

TASK_KINDS = ("reaching", "disc-insertion")
"""The task kinds of :mod:`.task` (which builds environments, so it imports this module)."""
REACHING, DISC_INSERTION = TASK_KINDS
COMBINED = "combined"
STRENGTHS = (1, 2, 3)
"""Mild, middle, strong: strength 3 is meant to make a policy trained unperturbed fail."""
STAGES = ("light", "scene", "camera", "image")
"""Where a factor acts: the renderer's light, the episode's bodies and textures, the camera
that renders, or the rendered uint8 image."""

# --- the settings of each factor at strengths 1, 2, 3 (this project's choice) ------------------
LIGHT_DIRECTIONS = ((0.7, -0.2, 0.7), (0.9, -0.1, 0.45), (1.0, 0.0, 0.25))
"""Towards grazing: 44, 26 and 14 degrees above the horizon (the project's light is 63); a
trial at (1, 0, 0.25) took the policies to 0% success."""
LIGHT_COLOURS = ((1.0, 0.8, 0.6), (1.0, 0.55, 0.25), (1.0, 0.35, 0.1))
"""Warmer and warmer tints of the white light; the middle one is a warm lamp."""
LIGHT_BALANCES = ((0.45, 0.5, 0.15), (0.3, 0.7, 0.4), (0.15, 0.9, 0.8))
"""Ambient, diffuse and specular coefficients, from TinyRenderer's 0.6, 0.35, 0.05 towards a
hard light: darker shadows, brighter lit faces, stronger highlights."""
TABLE_STYLES = ("recoloured", "repatterned", "busy")
"""The table top in another colour; in another pattern and colour, the floor retinted; a busy
multicoloured pattern on the table and the floor (:func:`.perturb_scene.table_and_floor`)."""
DISTRACTOR_COUNTS = (2, 4, 8)  # random distractors added (the random mode adds 3)
DISTRACTOR_SCALES = (1.5, 2.0, 3.0)  # every distractor's size multiplied
DISTRACTOR_BLENDS = (0.4, 0.7, 1.0)  # fraction of the way to the target's dominant colour
NEAR_COUNTS = (1, 2, 3)  # distractors moved to within 10 cm of the target
TARGET_HUE_SHIFTS = (20.0, 45.0, 90.0)  # degrees of hue the target's texture is turned by
DECOY_HUE_SHIFTS = (60.0, 25.0, 0.0)  # the decoy's texture: the target's, turned less and less
CAMERA_MOUNTS = ((1.0, 0.005), (2.0, 0.01), (3.0, 0.02))
"""Mounting error: degrees of rotation and metres of offset of the rendering camera."""
FOV_SCALES = (1.03, 1.06, 1.10)
"""Vertical field of view multiplied (wider: the target looks smaller, so farther away)."""
OCCLUSION_FRACTIONS = (0.10, 0.20, 0.35)  # of the image's area, one grey patch per episode
BLUR_SIGMAS = (1.0, 2.0, 4.0)  # Gaussian blur, pixels of the stored image
NOISE_SIGMAS = (4.0, 10.0, 25.0)  # Gaussian sensor noise, grey levels of 255
JPEG_QUALITIES = (50, 20, 5)  # OpenCV's JPEG quality (95 is its default)


@dataclass(frozen=True)
class Factor:
    """One factor: where it acts, what it changes (``what`` is formatted with the setting),
    its setting at strengths 1, 2, 3 and the tasks that offer it."""

    stage: str
    what: str
    settings: tuple
    tasks: tuple[str, ...] = TASK_KINDS


FACTORS: dict[str, Factor] = {
    "light_direction": Factor("light", "light direction {} (was (0.4, -0.3, 1))", LIGHT_DIRECTIONS),
    "light_colour": Factor("light", "light colour {} (was white)", LIGHT_COLOURS),
    "light_balance": Factor(
        "light", "ambient, diffuse, specular {} (were 0.6, 0.35, 0.05)", LIGHT_BALANCES
    ),
    "table_texture": Factor("scene", "unseen table and floor textures: {}", TABLE_STYLES),
    "distractor_count": Factor(
        "scene", "{} random distractors added (as many as fit)", DISTRACTOR_COUNTS
    ),
    "distractor_size": Factor("scene", "distractors scaled x{}", DISTRACTOR_SCALES),
    "distractor_colour": Factor(
        "scene", "distractors recoloured {} of the way to the target's colour", DISTRACTOR_BLENDS
    ),
    "distractor_near": Factor(
        "scene", "{} of the distractors moved within 10 cm of the target", NEAR_COUNTS, (REACHING,)
    ),
    "target_hue": Factor(
        "scene", "target texture's hue turned by {} degrees", TARGET_HUE_SHIFTS, (REACHING,)
    ),
    "decoy": Factor(
        "scene",
        "a decoy, the target's shape and texture, hue turned by {} degrees",
        DECOY_HUE_SHIFTS,
        (REACHING,),
    ),
    "camera_mount": Factor(
        "camera",
        "rendering camera turned {0[0]} degrees and shifted {0[1]} m on its mount",
        CAMERA_MOUNTS,
    ),
    "field_of_view": Factor("camera", "vertical field of view x{}", FOV_SCALES),
    "occlusion": Factor("image", "a grey patch over {} of the image's area", OCCLUSION_FRACTIONS),
    "blur": Factor("image", "Gaussian blur of sigma {} px", BLUR_SIGMAS),
    "sensor_noise": Factor("image", "Gaussian noise of sigma {} grey levels", NOISE_SIGMAS),
    "jpeg": Factor("image", "JPEG compression at quality {}", JPEG_QUALITIES),
}
"""The registry. Image factors apply in this order (a patch on the lens, the optics, the
sensor, the compression); ``combined`` is every factor a task offers at once."""


@dataclass(frozen=True)
class Perturbation:
    """A factor of :data:`FACTORS` (or ``combined``) at a strength of :data:`STRENGTHS`, with
    the seed of its own randomness (textures, places, noise), drawn per episode with the
    episode's spec (:func:`episode_key`). Build one with :func:`perturbation`,
    which also checks that the task offers it."""

    factor: str
    strength: int
    seed: int = 0

    def __post_init__(self) -> None:
        if self.factor not in FACTORS and self.factor != COMBINED:
            raise ValueError(
                f"unknown perturbation factor {self.factor!r}; choose one of "
                f"{', '.join([*FACTORS, COMBINED])}"
            )
        _check_strength(self.strength)
        if not _is_integer(self.seed) or self.seed < 0:
            raise ValueError(f"perturbation seed {self.seed!r} is not a non-negative integer")

    def describe(self) -> str:
        """One line: the factor, its strength and what it changes, with its numbers."""
        head = f"{self.factor} {self.strength} (seed {self.seed})"
        if self.factor == COMBINED:
            return f"{head}: every factor the task offers, at strength {self.strength} at once"
        factor = FACTORS[self.factor]
        return f"{head}: {factor.what.format(factor.settings[self.strength - 1])}"


def _is_integer(value: Any) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _check_strength(strength: Any) -> None:
    if not _is_integer(strength) or strength not in STRENGTHS:
        raise ValueError(
            f"perturbation strength {strength!r} is not one of {', '.join(map(str, STRENGTHS))}"
        )


def _check_kind(task_kind: str) -> None:
    if task_kind not in TASK_KINDS:
        raise ValueError(f"unknown task {task_kind!r}; choose one of {', '.join(TASK_KINDS)}")


def factors_for(task_kind: str) -> tuple[str, ...]:
    """The factors a ``task_kind`` task offers, ``combined`` last."""
    _check_kind(task_kind)
    return (*(name for name, f in FACTORS.items() if task_kind in f.tasks), COMBINED)


def check_offered(perturbation: Perturbation, task_kind: str) -> None:
    """Raise a one-line ``ValueError`` unless the ``task_kind`` task offers ``perturbation``."""
    offered = factors_for(task_kind)
    if perturbation.factor not in offered:
        raise ValueError(
            f"perturbation factor {perturbation.factor!r} is not offered by the {task_kind} "
            f"task; choose one of {', '.join(offered)}"
        )


def perturbation(factor: str, strength: int, task_kind: str, seed: int = 0) -> Perturbation:
    """The perturbation ``factor`` at ``strength`` for a ``task_kind`` task; a one-line
    ``ValueError`` names a bad value and what is allowed."""
    offered = factors_for(task_kind)
    if factor not in FACTORS and factor != COMBINED:
        raise ValueError(
            f"unknown perturbation factor {factor!r}; choose one of {', '.join(offered)}"
        )
    _check_strength(strength)
    made = Perturbation(factor, int(strength), int(seed) if _is_integer(seed) else seed)
    check_offered(made, task_kind)
    return made


# --- what a perturbation sets ---------------------------------------------------------------
def components(perturbation: Perturbation | None, task_kind: str) -> tuple[Perturbation, ...]:
    """The single factors ``perturbation`` is made of in a ``task_kind`` task: itself, every
    offered factor at its strength for ``combined``, none for ``None``."""
    if perturbation is None:
        return ()
    if perturbation.factor != COMBINED:
        return (perturbation,)
    return tuple(replace(perturbation, factor=name) for name in factors_for(task_kind)[:-1])


def setting(perturbation: Perturbation | None, task_kind: str, factor: str) -> Any:
    """The setting of ``factor`` that ``perturbation`` applies (``None``: it does not)."""
    for part in components(perturbation, task_kind):
        if part.factor == factor:
            return FACTORS[factor].settings[part.strength - 1]
    return None


def lighting(perturbation: Perturbation | None, task_kind: str) -> Lighting:
    """The light to render under: the project's, with what the light factors change."""
    direction = setting(perturbation, task_kind, "light_direction") or LIGHT_DIRECTION
    balance = setting(perturbation, task_kind, "light_balance") or (None, None, None)
    colour = setting(perturbation, task_kind, "light_colour")
    return Lighting(direction, colour, *balance)


def rendering_intrinsics(
    intrinsics: CameraIntrinsics, perturbation: Perturbation | None, task_kind: str
) -> CameraIntrinsics:
    """The intrinsics the camera renders (and the target pixel is projected) with."""
    scale = setting(perturbation, task_kind, "field_of_view")
    return intrinsics if scale is None else replace(intrinsics, fov_deg=intrinsics.fov_deg * scale)


MOUNT_STREAM = 41  # the mount's directions: their own stream of the perturbation's seed


def camera_mount(
    perturbation: Perturbation | None, task_kind: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """The mounting error ``(offset, rotation)``: the rendering camera sits ``offset`` (m,
    camera frame) from the camera robot's pose, turned by ``rotation`` (3x3, camera frame).
    Its directions come from the seed alone: one mount for every episode, the same at every
    strength (only the sizes grow)."""
    mount = setting(perturbation, task_kind, "camera_mount")
    if mount is None:
        return None
    degrees, metres = mount
    rng = np.random.default_rng([MOUNT_STREAM, perturbation.seed])
    axis, offset = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 3)))
    rotation, _ = cv2.Rodrigues(np.deg2rad(degrees) * axis)
    return metres * offset, rotation


# --- per-episode randomness -------------------------------------------------------------------
SEED_OFFSET = 1_000_000  # a perturbation's streams apart from the episodes' own (episode_rng)


def episode_key(spec: EpisodeSpec) -> int:
    """A stable number of an episode (the same in every process, unlike ``hash``): a
    perturbation's randomness is drawn per episode with it, so a spec is perturbed the same
    way wherever and however often it runs."""
    return zlib.crc32(json.dumps(spec.to_dict(), sort_keys=True).encode())


def perturbation_rng(
    perturbation: Perturbation, key: int, factor: str, *more: int
) -> np.random.Generator:
    """The random stream of ``factor`` in the episode ``key`` (``more``: e.g. a frame's step),
    independent of every other factor's, so ``combined`` draws what each factor draws alone."""
    spawn = (key, list(FACTORS).index(factor), *more)
    return np.random.default_rng(
        np.random.SeedSequence(perturbation.seed + SEED_OFFSET, spawn_key=spawn)
    )
