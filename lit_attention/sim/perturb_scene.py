"""What the scene factors of :mod:`.perturb` do to an episode: its distractors, a decoy, the
target's texture and the table's and floor's textures.

NumPy and OpenCV only: these return specs and texture images, which the environments put into
their worlds (:mod:`.perturb_env`). Distractor changes keep clear of the target the way the
layout does (:data:`~.layout.CLEARANCE`), so the target is never covered by a perturbation that
is not about covering it.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from lit_attention.sim.layout import CLEARANCE, free_place, sample_random_distractor
from lit_attention.sim.perturb import (
    TABLE_STYLES,
    Perturbation,
    components,
    perturbation_rng,
    setting,
)
from lit_attention.sim.scenes import TABLE_SIZE, EpisodeSpec, PlacedDistractor, SceneSpec
from lit_attention.sim.textures import (
    TABLE_TEXTURE_SIZE,
    TEXTURES,
    floor_texture,
    table_texture,
)

DISTRACTOR_FACTORS = ("distractor_count", "distractor_size", "distractor_colour", "distractor_near")
NEAR_GAP = (0.01, 0.10)
"""``distractor_near``: the gap (m) between the target's and a moved distractor's footprints
(their bounding circles), so the distractor stands within 10 cm of the target, never on it."""
DECOY_DISTANCE = (0.15, 0.35)
"""The decoy's centre this far (m) from the target's: away from it, yet in the start view."""
DECOY_CLEARANCE = 0.02  # m between the decoy's footprint and a distractor's
_DECOY_TRIES = 200  # then the last place drawn is kept, whatever it touches
TABLE_PATTERNS = ("wood", "checker", "speckle")  # the scenes' table patterns (SceneSpec)
TEXTURE_VARIANTS = 8
"""Table textures per perturbation, one drawn per episode: enough to vary, and a bound on the
textures a long evaluation uploads to PyBullet."""
BUSY_SHAPES = 400  # coloured rectangles and discs of a busy texture
FLOOR_TEXTURE_SIZE = 256  # textures.floor_texture's default


# --- distractors ------------------------------------------------------------------------------
def perturb_episode(
    perturbation: Perturbation | None,
    task_kind: str,
    spec: EpisodeSpec,
    scene: SceneSpec,
    key: int,
    keep_clear: tuple[tuple[float, float], ...] = (),
) -> EpisodeSpec:
    """``spec`` with its distractors changed by the distractor factors (in the registry's
    order: added, scaled, recoloured, moved near); ``keep_clear``: more places new distractors
    keep clear of (the disc task's arm base). The start offset and the target stay."""
    for part in components(perturbation, task_kind):
        if part.factor not in DISTRACTOR_FACTORS:
            continue
        value = setting(part, task_kind, part.factor)
        rng = perturbation_rng(part, key, part.factor)
        if part.factor == "distractor_count":
            spec = _added(spec, scene, value, rng, keep_clear)
        elif part.factor == "distractor_size":
            spec = _scaled(spec, scene, value)
        elif part.factor == "distractor_colour":
            spec = _recoloured(spec, scene, value)
        elif part.factor == "distractor_near":
            spec = _moved_near(spec, scene, value, rng)
    return spec


def _added(spec, scene, count, rng, keep_clear) -> EpisodeSpec:
    """``count`` random distractors placed by the layout's rule around the target and the
    episode's own; one that finds no place (only on the most crowded tables) is left out."""
    occupied = [np.asarray(xy) for xy in (scene.target_centre(spec.target)[:2], *keep_clear)]
    occupied += [np.asarray(d.position[:2]) for d in spec.distractors]
    added = []
    for _ in range(count):
        placed = free_place(sample_random_distractor(rng), occupied, rng)
        if placed is not None:
            occupied.append(np.asarray(placed.position[:2]))
            added.append(placed)
    return replace(spec, distractors=spec.distractors + tuple(added))


def _scaled(spec, scene, scale: float) -> EpisodeSpec:
    """Every distractor ``scale`` times larger, still resting on the table; one that would now
    be nearer the target than the layout allows is pushed straight away from it."""
    centre = scene.target_centre(spec.target)[:2]
    scaled = []
    for d in spec.distractors:
        size = tuple(float(s * scale) for s in d.size)
        away = np.asarray(d.position[:2]) - centre
        distance = max(float(np.linalg.norm(away)), 1e-9)
        xy = centre + away / distance * max(distance, max(size) + CLEARANCE)
        scaled.append(replace(d, size=size, position=(*map(float, xy), size[2] / 2)))
    return replace(spec, distractors=tuple(scaled))


def dominant_colour(scene: SceneSpec) -> np.ndarray:
    """The target's dominant colour (RGB in 0..1): its texture's base colour, the first of the
    scene's target colours (a quarter of the face and most of its discs)."""
    return np.asarray(scene.target_colours[0], dtype=np.float64) / 255.0


def _recoloured(spec, scene, blend: float) -> EpisodeSpec:
    target = dominant_colour(scene)
    recoloured = [
        replace(
            d, colour=tuple(float(c) for c in (1 - blend) * np.asarray(d.colour) + blend * target)
        )
        for d in spec.distractors
    ]
    return replace(spec, distractors=tuple(recoloured))


def _footprint(size) -> float:
    """Radius (m) of the circle around a body's xy extent, whatever its yaw."""
    return float(np.hypot(size[0], size[1]) / 2)


def _moved_near(spec, scene, count: int, rng) -> EpisodeSpec:
    """The first ``count`` distractors (random ones added if the episode has fewer) moved to
    evenly spread directions around the target, each :data:`NEAR_GAP` from it."""
    distractors = list(spec.distractors)
    while len(distractors) < count:
        d = sample_random_distractor(rng)
        distractors.append(PlacedDistractor(d.shape, d.size, d.colour, (0.0, 0.0, 0.0), 0.0))
    centre = scene.target_centre(spec.target)[:2]
    reach = _footprint(scene.target_size)
    start = rng.uniform(0.0, 2.0 * np.pi)
    for k in range(count):
        d = distractors[k]
        distance = reach + _footprint(d.size) + rng.uniform(*NEAR_GAP)
        angle = start + 2.0 * np.pi * k / count
        xy = centre + distance * np.array([np.cos(angle), np.sin(angle)])
        distractors[k] = replace(d, position=(*map(float, xy), d.size[2] / 2))
    return replace(spec, distractors=tuple(distractors))


# --- the decoy and the target's texture ---------------------------------------------------------
def decoy_placement(
    perturbation: Perturbation | None,
    task_kind: str,
    spec: EpisodeSpec,
    scene: SceneSpec,
    key: int,
) -> PlacedDistractor | None:
    """Where the decoy stands (the target's shape, size and yaw; its colour field unused, it is
    textured), :data:`DECOY_DISTANCE` from the target and clear of the distractors; ``None``
    without the decoy factor."""
    parts = [p for p in components(perturbation, task_kind) if p.factor == "decoy"]
    if not parts:
        return None
    rng = perturbation_rng(parts[0], key, "decoy")
    centre = scene.target_centre(spec.target)
    reach = _footprint(scene.target_size)
    limit = np.array([TABLE_SIZE[0], TABLE_SIZE[1]]) / 2 - reach
    others = [(np.asarray(d.position[:2]), _footprint(d.size)) for d in spec.distractors]
    for _ in range(_DECOY_TRIES):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        xy = centre[:2] + rng.uniform(*DECOY_DISTANCE) * np.array([np.cos(angle), np.sin(angle)])
        on_table = bool(np.all(np.abs(xy) <= limit))
        clear = all(np.linalg.norm(xy - o) >= r + reach + DECOY_CLEARANCE for o, r in others)
        if on_table and clear:
            break
    yaw = 0.0 if spec.target is None else spec.target.yaw
    position = (float(xy[0]), float(xy[1]), float(centre[2]))
    return PlacedDistractor(scene.target_shape, scene.target_size, (1.0, 1.0, 1.0), position, yaw)


def hue_shifted(image: np.ndarray, degrees: float) -> np.ndarray:
    """An RGB uint8 image with its hue turned by ``degrees`` (greys stay; 0: a copy)."""
    if degrees % 360 == 0:
        return image.copy()
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)  # OpenCV's hue: 0..179, degrees / 2
    hue = (hsv[..., 0].astype(np.int32) + round(degrees / 2)) % 180
    hsv[..., 0] = hue.astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


# --- the table and the floor ------------------------------------------------------------------
TEXTURE_STREAM = 43  # the table variants: their own stream of the perturbation's seed


def table_variant(perturbation: Perturbation | None, task_kind: str, key: int) -> int | None:
    """Which of the :data:`TEXTURE_VARIANTS` table textures episode ``key`` gets (``None``:
    the scene's own)."""
    parts = [p for p in components(perturbation, task_kind) if p.factor == "table_texture"]
    if not parts:
        return None
    return int(perturbation_rng(parts[0], key, "table_texture").integers(TEXTURE_VARIANTS))


def table_and_floor(
    scene: SceneSpec, style: str, seed: int, variant: int, textures: str = TEXTURES[0]
) -> tuple[np.ndarray, np.ndarray]:
    """Variant ``variant`` of the ``style`` (:data:`~.perturb.TABLE_STYLES`) table top and
    floor textures: never the scene's (another colour; another pattern; a busy mosaic)."""
    rng = np.random.default_rng([TEXTURE_STREAM, seed, variant, TABLE_STYLES.index(style)])
    if style == "busy":
        return _busy(rng, TABLE_TEXTURE_SIZE), _busy(rng, FLOOR_TEXTURE_SIZE)
    if style == "recoloured":
        table = replace(scene, table_colour=_turned(rng, scene.table_colour))
        return table_texture(table, textures=textures), floor_texture()
    others = [p for p in TABLE_PATTERNS if p != scene.table_pattern]
    pattern = others[int(rng.integers(len(others)))]
    table = replace(
        scene, name=f"{scene.name}-{variant}", table_colour=_colour(rng), table_pattern=pattern
    )
    tint = np.asarray(_colour(rng), np.float32) / 128.0
    floor = np.clip(floor_texture().astype(np.float32) * tint, 0, 255).astype(np.uint8)
    return table_texture(table, textures=textures), floor


def _turned(rng: np.random.Generator, colour: tuple[int, int, int]) -> tuple[int, int, int]:
    """``colour`` with its hue turned by 90-270 degrees (saturated enough to show it)."""
    pixel = np.asarray(colour, np.uint8).reshape(1, 1, 3)
    hsv = cv2.cvtColor(pixel, cv2.COLOR_RGB2HSV)
    hsv[..., 1] = max(int(hsv[0, 0, 1]), 100)
    turned = hue_shifted(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), rng.uniform(90.0, 270.0))
    return tuple(int(v) for v in turned[0, 0])


def _colour(rng: np.random.Generator) -> tuple[int, int, int]:
    """A random colour of middle saturation and value (RGB 0..255)."""
    hsv = np.array([[[rng.integers(180), rng.integers(80, 200), rng.integers(90, 220)]]], np.uint8)
    return tuple(int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def _busy(rng: np.random.Generator, size: int) -> np.ndarray:
    """A busy mosaic: :data:`BUSY_SHAPES` saturated rectangles and discs on a random colour."""
    image = np.empty((size, size, 3), np.uint8)
    image[:] = _colour(rng)
    for _ in range(BUSY_SHAPES):
        colour = tuple(int(v) for v in rng.integers(0, 256, 3))
        x, y = (int(v) for v in rng.integers(0, size, 2))
        extent = int(rng.integers(size // 40, size // 8))
        if rng.random() < 0.5:
            cv2.rectangle(image, (x, y), (x + extent, y + extent // 2), colour, -1)
        else:
            cv2.circle(image, (x, y), extent // 2, colour, -1)
    return image
