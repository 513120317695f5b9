"""Where things stand in an episode: start offsets, the target's placement, the distractors.

Every draw comes from the episode's own random stream (:func:`episode_rng`), so an episode is
the same whichever worker samples it and however often a generation is resumed; a fixed
target draws nothing, so a fixed scene's episodes are what they always were.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from lit_attention.sim.scenes import (
    DISTRACTOR_MODES,
    DISTRACTOR_SHAPES,
    TABLE_SIZE,
    TARGET_PLACEMENTS,
    Distractor,
    EpisodeSpec,
    PlacedDistractor,
    SceneSpec,
    TargetPlacement,
)

START_XY_RANGE = 0.4  # x, y ~ U(-0.4, 0.4) m (original code)
START_Z_RANGE = 0.3  # z ~ U(-0.3, 0.3) m (original code)
START_TILT_RANGE = np.pi / 15  # roll, pitch ~ U(-pi/15, pi/15) (original code)
START_YAW_STD = np.pi / 5  # yaw ~ N(0, pi/5) (original code)

RANDOM_TARGET_XY = 0.25
"""Random placement (ours): the target's centre x, y ~ U(-0.25, 0.25) m on the 1.2 x 1.0 m
table, so its place, not the table's edges, tells where to go; its yaw ~ U(0, 2 pi)."""

RANDOM_DISTRACTORS = 3  # random distractors added per episode (original code)
RANDOM_SIZE_RANGE = (0.02, 0.2)  # size per axis, m (original code)
CLEARANCE = 0.05  # xy clearance beyond max(size) from the target and other objects (original)
_MAX_PLACEMENT_TRIES = 500  # per object, before the whole layout is re-sampled
_MAX_LAYOUT_TRIES = 200


def episode_rng(seed: int, index: int, stream: int = 0) -> np.random.Generator:
    """The random stream of episode ``index``: independent of workers and of resumption.
    ``stream > 0`` gives another independent stream of the same episode."""
    key = (index,) if stream == 0 else (index, stream)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


@dataclass(frozen=True)
class StartRanges:
    """Start offsets: x, y ~ U(-xy, xy), z ~ U(-z, z), roll, pitch ~ U(-tilt, tilt) and yaw ~
    N(0, yaw_std), the original code's form for both tasks (m, rad)."""

    xy: float = START_XY_RANGE
    z: float = START_Z_RANGE
    tilt: float = START_TILT_RANGE
    yaw_std: float = START_YAW_STD


def sample_start_offset(
    rng: np.random.Generator, ranges: StartRanges = StartRanges()
) -> tuple[float, ...]:
    """Start offset ``[dx, dy, dz, droll, dpitch, dyaw]`` (the reaching scenes' ranges by
    default)."""
    xy = rng.uniform(-ranges.xy, ranges.xy, 2)
    z = rng.uniform(-ranges.z, ranges.z)
    tilt = rng.uniform(-ranges.tilt, ranges.tilt, 2)
    yaw = rng.normal(0.0, ranges.yaw_std)
    return tuple(float(v) for v in (*xy, z, *tilt, yaw))


def sample_random_distractor(rng: np.random.Generator) -> Distractor:
    """A random distractor: shape, per-axis size (one value for a sphere) and colour."""
    shape = DISTRACTOR_SHAPES[int(rng.integers(len(DISTRACTOR_SHAPES)))]
    size = rng.uniform(*RANDOM_SIZE_RANGE, 3)
    if shape == "sphere":
        size[:] = size[0]
    colour = rng.uniform(0.0, 1.0, 3)
    return Distractor(shape, tuple(float(v) for v in size), tuple(float(v) for v in colour))


def sample_target_placement(rng: np.random.Generator, turned: bool) -> TargetPlacement:
    """A random target placement: x, y ~ U(-0.25, 0.25) m and, when ``turned``, yaw ~ U(0,
    2 pi) (else 0; drawn either way, so both placements put the target at the same places)."""
    x, y = rng.uniform(-RANDOM_TARGET_XY, RANDOM_TARGET_XY, 2)
    yaw = float(rng.uniform(0.0, 2.0 * np.pi))
    return TargetPlacement(float(x), float(y), yaw if turned else 0.0)


def place_distractors(
    distractors: list[Distractor],
    scene: SceneSpec,
    rng: np.random.Generator,
    occupied_xy: tuple[tuple[float, float], ...] = (),
    target: TargetPlacement | None = None,
) -> tuple[PlacedDistractor, ...]:
    """Rejection-sample xy positions on the table, each at least ``max(size) + 5 cm`` (in xy)
    from the target (wherever ``target`` puts it), from ``occupied_xy`` and from the
    distractors placed before it; yaw ~ U(0, 2 pi). Distractors rest on the table. A crowded
    table is re-sampled as a whole."""
    occupied = (tuple(scene.target_centre(target)[:2]), *occupied_xy)
    for _ in range(_MAX_LAYOUT_TRIES):
        placed = _try_layout(distractors, rng, occupied)
        if placed is not None:
            return placed
    raise RuntimeError(
        f"could not fit {len(distractors)} distractors on the {TABLE_SIZE[0]}x{TABLE_SIZE[1]} m "
        "table with the required clearance"
    )


def _try_layout(distractors, rng, occupied_xy) -> tuple[PlacedDistractor, ...] | None:
    occupied = [np.asarray(xy) for xy in occupied_xy]
    placed = []
    for distractor in distractors:
        one = free_place(distractor, occupied, rng)
        if one is None:
            return None
        occupied.append(np.asarray(one.position[:2]))
        placed.append(one)
    return tuple(placed)


def free_place(
    distractor: Distractor, occupied: list[np.ndarray], rng: np.random.Generator
) -> PlacedDistractor | None:
    """``distractor`` resting on the table at least ``max(size) + 5 cm`` (in xy) from every
    point of ``occupied``, yaw ~ U(0, 2 pi); ``None`` when no such place is drawn in 500 tries."""
    half_x, half_y = TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2
    reach = max(distractor.size) / 2
    clearance = max(distractor.size) + CLEARANCE
    for _ in range(_MAX_PLACEMENT_TRIES):
        xy = rng.uniform([-half_x + reach, -half_y + reach], [half_x - reach, half_y - reach])
        if all(np.linalg.norm(xy - other) >= clearance for other in occupied):
            yaw = float(rng.uniform(0.0, 2.0 * np.pi))
            position = (float(xy[0]), float(xy[1]), distractor.size[2] / 2.0)
            return PlacedDistractor(
                distractor.shape, distractor.size, distractor.colour, position, yaw
            )
    return None


def sample_distractors(
    scene: SceneSpec, mode: str, rng: np.random.Generator, target: TargetPlacement | None = None
) -> tuple[PlacedDistractor, ...]:
    """Distractors of one episode for ``mode`` in ``none``, ``scene`` or ``random``, around the
    target (``target``: a random placement, ``None`` the fixed one)."""
    if mode not in DISTRACTOR_MODES:
        raise ValueError(f"unknown distractor mode {mode!r}; choose one of {DISTRACTOR_MODES}")
    if mode == "none":
        return ()
    chosen = list(scene.distractors)
    if mode == "random":
        chosen += [sample_random_distractor(rng) for _ in range(RANDOM_DISTRACTORS)]
    return place_distractors(chosen, scene, rng, target=target)


def sample_episode(
    scene: SceneSpec,
    mode: str,
    rng: np.random.Generator,
    zero_offset: bool = False,
    placement: str = "fixed",
) -> EpisodeSpec:
    """A start offset (zero for the first demonstration, as in the original), with a random
    ``placement`` the target's place, then the distractors around it (a fixed target draws
    exactly what it always drew)."""
    if placement not in TARGET_PLACEMENTS:
        raise ValueError(
            f"unknown target placement {placement!r}; choose one of {', '.join(TARGET_PLACEMENTS)}"
        )
    offset = (0.0,) * 6 if zero_offset else sample_start_offset(rng)
    turned = placement == "random-yaw"
    target = None if placement == "fixed" else sample_target_placement(rng, turned)
    return EpisodeSpec(offset, sample_distractors(scene, mode, rng, target), target)


def add_random_distractors(
    spec: EpisodeSpec, scene: SceneSpec, rng: np.random.Generator
) -> EpisodeSpec:
    """The same episode with three random distractors injected around the existing ones
    (test-time robustness, thesis section 9.1.2)."""
    extra = [sample_random_distractor(rng) for _ in range(RANDOM_DISTRACTORS)]
    existing = tuple(d.position[:2] for d in spec.distractors)
    placed = place_distractors(extra, scene, rng, occupied_xy=existing, target=spec.target)
    return replace(spec, distractors=spec.distractors + placed)
