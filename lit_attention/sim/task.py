"""One description of a task: what is rendered, how long an episode lasts, what counts as success.

A :class:`Task` is written into every dataset's manifest and read back by everything that
builds an environment (generation, rollouts, ``evaluate``, the benchmarks), always through
:func:`make_env`, so a policy is evaluated on frames rendered exactly like its training frames
and judged by the same rule everywhere.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from lit_attention.sim.camera_robot import CameraIntrinsics
from lit_attention.sim.env import EPISODE_STEPS, SUCCESS_DISTANCE, ReachingEnv
from lit_attention.sim.scenes import get_scene

MAX_SUPERSAMPLE = 5
"""The thesis rendered 640x480 and stored 128x96 (section 4): 5x oversampling, the most allowed."""


@dataclass(frozen=True)
class Task:
    """A reaching task: scene, camera, renderer oversampling, episode length, success rule."""

    scene: str = "scene1"
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    supersample: int = 1
    episode_steps: int = EPISODE_STEPS
    success_distance: float = SUCCESS_DISTANCE

    def __post_init__(self) -> None:
        get_scene(self.scene)  # raises for an unknown scene
        if self.episode_steps < 1:
            raise ValueError(f"episode steps must be at least 1, got {self.episode_steps}")
        if self.success_distance <= 0:
            raise ValueError(f"success distance must be positive, got {self.success_distance}")
        if not 1 <= self.supersample <= MAX_SUPERSAMPLE:
            raise ValueError(f"supersample must be 1..{MAX_SUPERSAMPLE}, got {self.supersample}")

    def with_steps(self, steps: int | None) -> Task:
        """This task with another episode length (``None`` keeps it)."""
        return self if steps is None else replace(self, episode_steps=steps)

    def to_dict(self) -> dict:
        out = asdict(self)
        out["intrinsics"] = self.intrinsics.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Task:
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        known["intrinsics"] = CameraIntrinsics(**data.get("intrinsics", {}))
        return cls(**known)


def make_env(task: Task) -> ReachingEnv:
    """The environment of ``task``: the only way the project builds one."""
    return ReachingEnv(task.scene, task.intrinsics, task.supersample, task.success_distance)
