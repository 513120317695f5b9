"""One description of a task: what is rendered, how long an episode lasts, what counts as success.

A :class:`Task` is written into every dataset's manifest and read back by everything that
builds an environment (generation, rollouts, ``evaluate``, the benchmarks), always through
:func:`make_env`, so a policy is evaluated on frames rendered exactly like its training frames
and judged by the same rule everywhere. Its ``kind`` chooses the task: ``reaching`` (the camera
robot over one of Scenes 1-5, thesis chapters 4-8) or ``disc-insertion`` (a Panda inserting a
disc onto a peg seen from its wrist, thesis section 9.3); whatever differs between the two
(episodes, the expert, the demonstrator, the target point) is asked of the task here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from lit_attention.sim import disc_insertion
from lit_attention.sim.camera_robot import CameraIntrinsics
from lit_attention.sim.env import EPISODE_STEPS, SUCCESS_DISTANCE, ReachingEnv
from lit_attention.sim.expert import Demonstration, ExpertPolicy, demonstrate, in_slowdown_radius
from lit_attention.sim.layout import add_random_distractors, sample_distractors
from lit_attention.sim.layout import sample_episode as sample_reaching_episode
from lit_attention.sim.perturb import DISC_INSERTION, REACHING, TASK_KINDS, Perturbation
from lit_attention.sim.scenes import (
    DISTRACTOR_MODES,
    TARGET_PLACEMENTS,
    EpisodeSpec,
    SceneSpec,
    get_scene,
)
from lit_attention.sim.textures import TEXTURES

MAX_SUPERSAMPLE = 5
"""The thesis rendered 640x480 and stored 128x96 (section 4): 5x oversampling, the most allowed."""
DISC_DISTRACTOR_MODES = ("none", "random")  # the thesis's disc datasets: none or four random


@dataclass(frozen=True)
class Task:
    """A task: its kind and scene, camera, renderer oversampling, episode length, success
    rule, where its target stands and how the scene is textured (a disc-insertion task's scene
    is always ``disc_insertion``, its peg fixed, its textures detailed)."""

    scene: str = "scene1"
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    supersample: int = 1
    episode_steps: int = EPISODE_STEPS
    success_distance: float = SUCCESS_DISTANCE
    kind: str = REACHING
    target_placement: str = "fixed"
    textures: str = TEXTURES[0]

    @property
    def judged_by_distance(self) -> bool:
        """Whether success is the final distance to the target point under
        ``success_distance`` (reaching); the disc task judges the disc's place on the peg
        (``success_distance`` its xy tolerance to the axis), not a distance to the end point."""
        return self.kind == REACHING

    def __post_init__(self) -> None:
        if self.kind not in TASK_KINDS:
            raise ValueError(f"unknown task {self.kind!r}; choose one of {', '.join(TASK_KINDS)}")
        if self.target_placement not in self.target_placements:
            raise ValueError(
                f"target placement {self.target_placement!r} is not offered by the {self.kind} "
                f"task; choose one of {', '.join(self.target_placements)}"
            )
        offered = TEXTURES if self.kind == REACHING else TEXTURES[:1]
        if self.textures not in offered:
            raise ValueError(
                f"textures {self.textures!r} are not offered by the {self.kind} task; choose "
                f"one of {', '.join(offered)}"
            )
        if self.kind == REACHING:
            get_scene(self.scene)  # raises for an unknown scene
        if self.episode_steps < 1:
            raise ValueError(f"episode steps must be at least 1, got {self.episode_steps}")
        if self.success_distance <= 0:
            raise ValueError(f"success distance must be positive, got {self.success_distance}")
        if not 1 <= self.supersample <= MAX_SUPERSAMPLE:
            raise ValueError(f"supersample must be 1..{MAX_SUPERSAMPLE}, got {self.supersample}")

    @classmethod
    def of_kind(
        cls,
        kind: str,
        scene: str,
        intrinsics: CameraIntrinsics,
        supersample: int = 1,
        target_placement: str = "fixed",
        textures: str = TEXTURES[0],
    ) -> Task:
        """The task of ``kind`` with its own episode rules (disc insertion: 33 steps, 1.5 cm;
        the original code) and scene."""
        if kind == DISC_INSERTION:
            return cls(disc_insertion.DISC_SCENE.name, intrinsics, supersample,
                       disc_insertion.EPISODE_STEPS, disc_insertion.SUCCESS_XY, kind,
                       target_placement, textures)  # fmt: skip
        return cls(scene, intrinsics, supersample, kind=kind, target_placement=target_placement,
                   textures=textures)  # fmt: skip

    def with_steps(self, steps: int | None) -> Task:
        """This task with another episode length (``None`` keeps it)."""
        return self if steps is None else replace(self, episode_steps=steps)

    # --- what differs between the kinds ---------------------------------------------------
    @property
    def scene_spec(self) -> SceneSpec:
        """The scene: its target object and fixed distractors."""
        return disc_insertion.DISC_SCENE if self.kind == DISC_INSERTION else get_scene(self.scene)

    @property
    def distractor_modes(self) -> tuple[str, ...]:
        return DISC_DISTRACTOR_MODES if self.kind == DISC_INSERTION else DISTRACTOR_MODES

    @property
    def target_placements(self) -> tuple[str, ...]:
        """Where the target may stand: the peg is fixed; a reaching target fixed or random."""
        return ("fixed",) if self.kind == DISC_INSERTION else TARGET_PLACEMENTS

    def target_point(self, spec: EpisodeSpec | None = None) -> np.ndarray:
        """Where the expert goes in episode ``spec`` (``None``: the fixed placement): 5 cm
        above the reaching target, 2 cm above the peg base."""
        if self.kind == DISC_INSERTION:
            return disc_insertion.TARGET_POINT
        return self.scene_spec.target_point(None if spec is None else spec.target)

    def target_points(self, specs: list[EpisodeSpec], demo_index: np.ndarray) -> np.ndarray:
        """The target point of each frame ``(N, 3)``, from its demonstration's spec."""
        points = np.stack([self.target_point(spec) for spec in specs])
        return points[np.asarray(demo_index)]

    def sample_episode(
        self, mode: str, rng: np.random.Generator, zero_offset: bool = False
    ) -> EpisodeSpec:
        """A start offset (none for ``zero_offset``) and the distractors of ``mode``."""
        if mode not in self.distractor_modes:
            raise ValueError(
                f"distractors {mode!r} are not offered by the {self.kind} task; choose one of "
                f"{', '.join(self.distractor_modes)}"
            )
        if self.kind == DISC_INSERTION:
            return disc_insertion.sample_episode(mode, rng, zero_offset)
        return sample_reaching_episode(
            self.scene_spec, mode, rng, zero_offset, self.target_placement
        )

    def with_test_distractors(
        self, spec: EpisodeSpec, mode: str, rng: np.random.Generator
    ) -> EpisodeSpec:
        """``spec`` with other distractors for a test (``evaluate --test-distractors``):
        ``scene``, the scene's fixed ones placed afresh; ``random``, for reaching three random
        ones added to the episode's, for disc insertion four random ones instead of its own
        (the thesis's disc datasets have four)."""
        if self.kind == DISC_INSERTION:
            if mode != "random":
                raise ValueError(
                    f"test distractors {mode!r} are not offered by the disc-insertion task; "
                    "choose one of dataset, none, random"
                )
            return EpisodeSpec(spec.start_offset, disc_insertion.random_distractors(rng))
        if mode == "scene":
            distractors = sample_distractors(self.scene_spec, mode, rng, spec.target)
            return replace(spec, distractors=distractors)
        return add_random_distractors(spec, self.scene_spec, rng)

    def demonstrate(
        self, env: Any, spec: EpisodeSpec, rng: np.random.Generator, noise: float, noise_rng
    ) -> Demonstration:
        """The expert's demonstration of ``spec`` in ``env`` (:func:`make_env` of this task)."""
        if self.kind == DISC_INSERTION:
            from lit_attention.sim.disc_env import demonstrate_insertion

            return demonstrate_insertion(env, spec, noise, noise_rng)
        return demonstrate(env, spec, rng, noise, noise_rng)

    def expert(self) -> Any:
        """The analytic expert as a policy (it reads the privileged camera pose and target)."""
        if self.kind == DISC_INSERTION:
            return disc_insertion.DiscExpertPolicy()
        return ExpertPolicy()

    def near_target(self, camera_poses: np.ndarray, target_points: np.ndarray) -> np.ndarray:
        """Which frames (their camera poses ``(N, 6)`` and target points ``(N, 3)``, see
        :meth:`target_points`) are in the final approach: the reaching expert's slow-down
        radius, or the disc's descent onto the peg."""
        if self.kind == DISC_INSERTION:
            return disc_insertion.in_descent(camera_poses)
        return in_slowdown_radius(np.asarray(camera_poses)[:, :3], target_points)

    # --- the manifest ---------------------------------------------------------------------
    def to_dict(self) -> dict:
        out = asdict(self)
        out["intrinsics"] = self.intrinsics.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Task:
        """A task as :meth:`to_dict` wrote it (a manifest without ``kind``: reaching)."""
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        known["intrinsics"] = CameraIntrinsics(**data.get("intrinsics", {}))
        return cls(**known)


def make_env(
    task: Task, perturbation: Perturbation | None = None, segmentation: bool = False
) -> Any:
    """The environment of ``task``: the only way the project builds one. ``perturbation``
    (:func:`lit_attention.sim.perturb.perturbation`, evaluation only) changes what every
    episode renders; ``segmentation`` adds the target's pixels (``keys.TARGET_MASK``, the
    peg's for disc insertion) to every rendered observation. A perturbation the task does not
    offer raises a one-line ``ValueError``."""
    if task.kind == DISC_INSERTION:
        from lit_attention.sim.disc_env import DiscInsertionEnv  # loads the arm's URDF

        return DiscInsertionEnv(task.intrinsics, task.supersample, task.success_distance,
                                perturbation, segmentation)  # fmt: skip
    return ReachingEnv(task.scene, task.intrinsics, task.supersample, task.success_distance,
                       task.textures, perturbation, segmentation)  # fmt: skip
