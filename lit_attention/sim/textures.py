"""The procedural textures of the scenes (deterministic per scene): the targets' asymmetric,
multi-scale textures, the table tops and the floor."""

from __future__ import annotations

import cv2
import numpy as np

from lit_attention.sim.scenes import SceneSpec

# --- textures -----------------------------------------------------------------------------
TARGET_TEXTURE_SIZE = 512
"""Texels per side of the target texture. At the target point the camera is 2.5 cm above the
top face, which then spans well over 100 pixels: several hundred texels keep detail there."""


TABLE_TEXTURE_SIZE = 512


TEXTURES = ("detailed", "plain")
"""How the target and the table tops are drawn: ``detailed`` (the default) with discs, bars and
value noise on the target and noise on the table, so every crop is informative at every
distance; ``plain``: the target's four coloured quadrants and white corner triangle alone, the
table its pattern alone. The thesis describes its textures only as asymmetric; docs/task.md
says what ``plain`` is for (the spatial-feature claims)."""


NOISE_WAVELENGTHS = (64, 32, 16, 8, 4)
"""Octaves (in texels) of the value noise that gives every window of the target fine detail."""


NOISE_CONTRAST = 120.0
"""Grey-level swing (of 255) of the noise, added to the colours so dark ones get detail too;
the colours are first compressed into ``NOISE_HEADROOM..255-NOISE_HEADROOM`` so that the
noise is not clipped away on white or black."""


NOISE_HEADROOM = 45


NOISE_PERSISTENCE = 0.7  # amplitude of each octave relative to the coarser one


def _scene_rng(scene: SceneSpec, purpose: str) -> np.random.Generator:
    return np.random.default_rng([sum(map(ord, scene.name)), sum(map(ord, purpose))])


def value_noise(rng: np.random.Generator, size: int, wavelengths=NOISE_WAVELENGTHS) -> np.ndarray:
    """Fractal value noise ``(size, size)`` in ``[-0.5, 0.5]``: a random lattice per
    wavelength, cubic-interpolated, each octave ``NOISE_PERSISTENCE`` times the one before."""
    total = np.zeros((size, size), np.float32)
    for octave, wavelength in enumerate(wavelengths):
        cells = max(1, size // wavelength)
        lattice = rng.random((cells + 1, cells + 1), dtype=np.float32)
        smooth = cv2.resize(lattice, (size, size), interpolation=cv2.INTER_CUBIC)
        total += NOISE_PERSISTENCE**octave * smooth
    total -= total.min()
    return total / max(float(total.max()), 1e-6) - 0.5


def _add_noise(image: np.ndarray, noise: np.ndarray, contrast: float) -> np.ndarray:
    scale = (255 - 2 * NOISE_HEADROOM) / 255
    shaded = NOISE_HEADROOM + scale * image.astype(np.float32) + contrast * noise[..., None]
    return np.clip(shaded, 0, 255).astype(np.uint8)


def target_texture(
    scene: SceneSpec, size: int = TARGET_TEXTURE_SIZE, textures: str = TEXTURES[0]
) -> np.ndarray:
    """A target texture that is informative at every distance the camera sees it from.

    Coarse: four quadrants of different colours and a white corner triangle, so the yaw can
    be read when the target is 4-6 pixels wide (thesis section 4.3.1: a rotated camera must
    infer its pose from the texture). Mid-scale: discs and bars in the scene's colours, placed
    asymmetrically. Fine: fractal value noise down to a few texels, so no window on the face
    is flat when the camera hovers 2.5 cm above it. Deterministic per scene. ``plain``
    (:data:`TEXTURES`) keeps the coarse layer alone.
    """
    base, accent, mark = (np.asarray(c, np.uint8) for c in scene.target_colours)
    fourth = 255 - base  # a fourth colour far from the first
    half = size // 2
    image = np.empty((size, size, 3), np.uint8)
    image[:half, :half], image[:half, half:] = base, accent
    image[half:, half:], image[half:, :half] = mark, fourth
    corner = np.array([[0, 0], [size * 3 // 10, 0], [0, size * 3 // 10]], np.int32)
    cv2.fillPoly(image, [corner], (245, 245, 245))
    if textures == "plain":
        return image
    rng = _scene_rng(scene, "target")
    palette = [tuple(int(v) for v in c) for c in (base, accent, mark, fourth)]
    palette += [(245, 245, 245), (15, 15, 15)]
    for _ in range(24):
        centre = tuple(int(v) for v in rng.integers(0, size, 2))
        radius = int(rng.integers(size // 64, size // 14))
        cv2.circle(image, centre, radius, palette[int(rng.integers(len(palette)))], -1)
    for _ in range(8):
        x, y = (int(v) for v in rng.integers(0, size, 2))
        w, h = (int(v) for v in rng.integers(size // 40, size // 8, 2))
        cv2.rectangle(image, (x, y), (x + w, y + h // 4), palette[int(rng.integers(6))], -1)
    return _add_noise(image, value_noise(rng, size), NOISE_CONTRAST)


def table_texture(
    scene: SceneSpec, size: int = TABLE_TEXTURE_SIZE, textures: str = TEXTURES[0]
) -> np.ndarray:
    """A procedural table top: wood grain, checker or speckle around the scene's colour, with
    value noise for detail around the target at close range (not when ``plain``)."""
    rng = _scene_rng(scene, "table")
    colour = np.asarray(scene.table_colour, np.float32)
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    if scene.table_pattern == "wood":
        phase = rng.uniform(0, 2 * np.pi)
        shade = 0.8 + 0.2 * np.sin(x / 10.0 + 2.0 * np.sin(y / 74.0) + phase)
    elif scene.table_pattern == "checker":
        shade = np.where(((x // 64) + (y // 64)) % 2 == 0, 1.0, 0.75)
    else:
        shade = 0.75 + 0.25 * rng.random((size, size), dtype=np.float32)
    image = np.clip(shade[..., None] * colour, 0, 255).astype(np.uint8)
    if textures == "plain":
        return image
    return _add_noise(image, value_noise(rng, size), NOISE_CONTRAST / 3)


def floor_texture(size: int = 256) -> np.ndarray:
    """Grey floor tiles, so the floor is recognisable around the table."""
    y, x = np.mgrid[0:size, 0:size]
    tiles = np.where(((x // 16) + (y // 16)) % 2 == 0, 105, 70).astype(np.uint8)
    grout = (x % 16 == 0) | (y % 16 == 0)
    tiles[grout] = 40
    return np.repeat(tiles[..., None], 3, axis=-1)
