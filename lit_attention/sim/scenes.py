"""Scene 1-5 specifications and the records of an episode (what :mod:`.layout` samples).

The thesis scenes (section 4.3) differ in the target primitive, its asymmetric texture, the
table texture and a fixed set of 3, 3, 11, 7 and 8 distractors. The CoppeliaSim originals are
not available, so the textures are drawn procedurally here (deterministically) and the fixed
distractor attributes are written out below. Everything an episode needs to be replayed
exactly lives in an :class:`EpisodeSpec`, which is JSON-serialisable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Shape = Literal["cuboid", "sphere", "cylinder", "cone"]
DISTRACTOR_SHAPES: tuple[str, ...] = ("cuboid", "sphere", "cylinder", "cone")
DISTRACTOR_MODES: tuple[str, ...] = ("none", "scene", "random")
TARGET_PLACEMENTS: tuple[str, ...] = ("fixed", "random", "random-yaw")
"""``fixed``: the target at the table's centre in every episode (the thesis); ``random``: each
episode draws the target's place (beyond the thesis: the target must be found), its texture
still aligned with the world, so the target alone tells the camera's yaw, which the world-frame
action needs; ``random-yaw``: the place and the yaw, so the camera's yaw is told only by the
surroundings (the table's edges, the floor)."""

TABLE_SIZE = (1.2, 1.0, 0.04)
"""Table top extent (m); the target sits at its centre, the top surface at z = 0."""
FLOOR_Z = -0.75
"""Floor height (m): a table-height drop, visible around the table from the start poses."""
TARGET_POINT_HEIGHT = 0.05
"""The target point is 5 cm above the target object's centre (original code)."""
TARGET_EULER = np.zeros(3)
"""Target orientation: looking straight down (the zero orientation of the camera)."""
BASE_HEIGHT = 1.0
"""Height of the base start pose above the target point (m). Chosen so the expert needs about
29 steps on average to first arrival, as in the thesis datasets (section 4.3.2)."""


@dataclass(frozen=True)
class Distractor:
    """Fixed attributes of a distractor; ``size`` is the full extent along x, y, z (m)."""

    shape: str
    size: tuple[float, float, float]
    colour: tuple[float, float, float]


@dataclass(frozen=True)
class PlacedDistractor:
    """A distractor with its placement: all that is needed to rebuild it exactly."""

    shape: str
    size: tuple[float, float, float]
    colour: tuple[float, float, float]
    position: tuple[float, float, float]
    yaw: float

    def to_dict(self) -> dict:
        return {
            "shape": self.shape,
            "size": list(self.size),
            "colour": list(self.colour),
            "position": list(self.position),
            "yaw": self.yaw,
        }

    @classmethod
    def from_dict(cls, data: dict) -> PlacedDistractor:
        return cls(
            shape=str(data["shape"]),
            size=tuple(float(v) for v in data["size"]),
            colour=tuple(float(v) for v in data["colour"]),
            position=tuple(float(v) for v in data["position"]),
            yaw=float(data["yaw"]),
        )


@dataclass(frozen=True)
class TargetPlacement:
    """Where a randomly placed target stands: its centre's x, y on the table (m), its yaw."""

    x: float
    y: float
    yaw: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    def to_dict(self) -> dict:
        return {"x": self.x, "y": self.y, "yaw": self.yaw}

    @classmethod
    def from_dict(cls, data: dict) -> TargetPlacement:
        return cls(float(data["x"]), float(data["y"]), float(data["yaw"]))


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: the start offset from the base pose, every distractor placement and, with
    random target placement, the target's (``None``: the scene's fixed place)."""

    start_offset: tuple[float, float, float, float, float, float]
    distractors: tuple[PlacedDistractor, ...] = field(default_factory=tuple)
    target: TargetPlacement | None = None

    def to_dict(self) -> dict:
        out = {
            "start_offset": list(self.start_offset),
            "distractors": [d.to_dict() for d in self.distractors],
        }
        if self.target is not None:  # a fixed target writes what it always wrote
            out["target"] = self.target.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict) -> EpisodeSpec:
        target = data.get("target")
        return cls(
            start_offset=tuple(float(v) for v in data["start_offset"]),
            distractors=tuple(PlacedDistractor.from_dict(d) for d in data["distractors"]),
            target=None if target is None else TargetPlacement.from_dict(target),
        )


@dataclass(frozen=True)
class SceneSpec:
    """What makes a scene: the target primitive, its texture, the table and the distractors."""

    name: str
    target_shape: str  # "cube", "sphere", "cylinder", "cone" or "hexagonal_prism"
    target_size: tuple[float, float, float]
    target_colours: tuple[tuple[int, int, int], tuple[int, int, int], tuple[int, int, int]]
    table_colour: tuple[int, int, int]
    table_pattern: str  # "wood", "checker" or "speckle"
    distractors: tuple[Distractor, ...]

    def target_centre(self, placement: TargetPlacement | None = None) -> np.ndarray:
        """The target object's centre: at the table's centre, or where ``placement`` puts it."""
        x, y = (0.0, 0.0) if placement is None else (placement.x, placement.y)
        return np.array([x, y, self.target_size[2] / 2.0])

    def target_point(self, placement: TargetPlacement | None = None) -> np.ndarray:
        """Where the expert goes: 5 cm above the target's centre."""
        return self.target_centre(placement) + np.array([0.0, 0.0, TARGET_POINT_HEIGHT])

    def base_pose(self, placement: TargetPlacement | None = None) -> np.ndarray:
        """Camera pose above the target looking down, before the start offset."""
        above = self.target_point(placement) + np.array([0, 0, BASE_HEIGHT])
        return np.concatenate([above, TARGET_EULER])


D = Distractor
SCENES: dict[str, SceneSpec] = {
    "scene1": SceneSpec(
        "scene1",
        "cube",
        (0.05, 0.05, 0.05),
        ((200, 30, 30), (250, 230, 60), (20, 20, 120)),
        (150, 100, 60),
        "wood",
        (
            D("cone", (0.112, 0.102, 0.058), (0.3, 0.87, 0.01)),
            D("cylinder", (0.106, 0.104, 0.077), (0.3, 0.28, 0.25)),
            D("cone", (0.08, 0.084, 0.12), (0.79, 0.62, 0.99)),
        ),
    ),
    "scene2": SceneSpec(
        "scene2",
        "sphere",
        (0.055, 0.055, 0.055),
        ((30, 140, 40), (240, 240, 240), (120, 20, 120)),
        (110, 110, 120),
        "checker",
        (
            D("sphere", (0.057, 0.057, 0.057), (0.04, 0.04, 0.51)),
            D("cone", (0.113, 0.09, 0.081), (0.5, 0.25, 0.01)),
            D("sphere", (0.055, 0.055, 0.055), (0.37, 0.0, 0.83)),
        ),
    ),
    "scene3": SceneSpec(
        "scene3",
        "cylinder",
        (0.05, 0.05, 0.05),
        ((30, 60, 200), (250, 160, 20), (240, 240, 240)),
        (170, 140, 100),
        "speckle",
        (
            D("cylinder", (0.061, 0.11, 0.081), (0.85, 0.64, 0.74)),
            D("cuboid", (0.047, 0.083, 0.081), (0.87, 0.36, 0.6)),
            D("cuboid", (0.071, 0.066, 0.052), (0.82, 0.38, 0.98)),
            D("cuboid", (0.087, 0.088, 0.091), (0.68, 0.15, 0.44)),
            D("sphere", (0.072, 0.072, 0.072), (0.22, 0.67, 0.3)),
            D("cuboid", (0.11, 0.093, 0.051), (0.85, 0.94, 0.9)),
            D("cone", (0.052, 0.055, 0.114), (0.55, 0.18, 0.88)),
            D("cylinder", (0.091, 0.086, 0.07), (0.41, 0.24, 0.04)),
            D("cone", (0.077, 0.084, 0.066), (0.75, 0.03, 0.37)),
            D("cone", (0.042, 0.05, 0.117), (0.66, 0.43, 0.52)),
            D("sphere", (0.068, 0.068, 0.068), (0.36, 0.52, 0.77)),
        ),
    ),
    "scene4": SceneSpec(
        "scene4",
        "cone",
        (0.06, 0.06, 0.05),
        ((240, 120, 20), (20, 20, 20), (60, 200, 220)),
        (90, 60, 40),
        "wood",
        (
            D("cone", (0.113, 0.052, 0.115), (0.01, 0.75, 0.81)),
            D("cylinder", (0.074, 0.105, 0.041), (0.63, 0.79, 0.51)),
            D("cuboid", (0.098, 0.058, 0.056), (0.36, 0.18, 0.35)),
            D("sphere", (0.086, 0.086, 0.086), (0.95, 0.44, 0.98)),
            D("cone", (0.081, 0.082, 0.112), (0.74, 0.58, 0.43)),
            D("cone", (0.073, 0.114, 0.045), (0.43, 0.52, 0.95)),
            D("cone", (0.06, 0.104, 0.094), (0.72, 0.63, 0.97)),
        ),
    ),
    "scene5": SceneSpec(
        "scene5",
        "hexagonal_prism",
        (0.055, 0.055, 0.04),
        ((230, 230, 30), (200, 20, 120), (20, 120, 60)),
        (200, 200, 190),
        "checker",
        (
            D("sphere", (0.072, 0.072, 0.072), (0.21, 0.92, 0.84)),
            D("sphere", (0.049, 0.049, 0.049), (0.59, 0.66, 0.31)),
            D("cuboid", (0.077, 0.09, 0.091), (0.18, 0.06, 0.41)),
            D("cone", (0.101, 0.105, 0.098), (0.11, 0.91, 0.8)),
            D("cylinder", (0.082, 0.113, 0.044), (0.03, 0.02, 0.25)),
            D("cone", (0.06, 0.055, 0.085), (0.04, 0.59, 0.17)),
            D("cuboid", (0.042, 0.065, 0.115), (0.54, 0.81, 0.66)),
            D("cylinder", (0.089, 0.055, 0.086), (0.04, 0.8, 0.96)),
        ),
    ),
}
del D


def get_scene(name: str) -> SceneSpec:
    """The scene called ``name``; a one-line error lists the known ones otherwise."""
    try:
        return SCENES[name]
    except KeyError:
        raise ValueError(f"unknown scene {name!r}; choose one of {', '.join(SCENES)}") from None
