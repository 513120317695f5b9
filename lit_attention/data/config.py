"""What determines a dataset's content: :class:`GenerationConfig`, the defaults of ``generate``
and of the DataModule's generation options, and each task's own defaults."""

from __future__ import annotations

from dataclasses import dataclass

from lit_attention.sim import disc_insertion
from lit_attention.sim.camera_robot import CameraIntrinsics
from lit_attention.sim.expert import MAX_NOISE
from lit_attention.sim.scenes import DISTRACTOR_MODES, get_scene
from lit_attention.sim.task import (
    DISC_DISTRACTOR_MODES,
    DISC_INSERTION,
    MAX_SUPERSAMPLE,
    REACHING,
    TASK_KINDS,
    Task,
)
from lit_attention.sim.textures import TEXTURES

DEFAULT_TEST_SEED = 2019  # test trajectories of the original code came from seed 2019


@dataclass(frozen=True)
class GenerationConfig:
    """Everything that determines a dataset's content (``task_kind``: reaching over
    ``scene``, or disc insertion, whose scene is its own; ``target_placement``: the reaching
    target at the table's centre, ``fixed``, or placed anew in every episode, ``random``, and
    also turned, ``random-yaw``; ``textures``: one of
    :data:`~lit_attention.sim.textures.TEXTURES`)."""

    scene: str = "scene1"
    distractors: str = "scene"
    demos: int = 150
    test_trajectories: int = 100
    seed: int = 0
    test_seed: int = DEFAULT_TEST_SEED
    width: int = 128
    height: int = 96
    fov_deg: float = 60.0
    supersample: int = 1
    expert_noise: float = 0.0
    task_kind: str = REACHING
    target_placement: str = "fixed"
    textures: str = TEXTURES[0]

    def __post_init__(self) -> None:
        if self.task_kind == DISC_INSERTION:  # its scene is its own, whatever --scene says
            object.__setattr__(self, "scene", disc_insertion.DISC_SCENE.name)

    def validate(self) -> None:
        """Raise ``ValueError`` with a one-line message for the first bad value."""
        if self.task_kind not in TASK_KINDS:
            raise ValueError(
                f"unknown task {self.task_kind!r}; choose one of {', '.join(TASK_KINDS)}"
            )
        if self.task_kind == REACHING:
            get_scene(self.scene)
        if self.distractors not in DISTRACTOR_MODES:
            raise ValueError(
                f"unknown distractor mode {self.distractors!r}; choose one of "
                f"{', '.join(DISTRACTOR_MODES)}"
            )
        if self.task_kind == DISC_INSERTION and self.distractors not in DISC_DISTRACTOR_MODES:
            raise ValueError(
                f"distractors {self.distractors!r} are not offered by the disc-insertion task; "
                f"choose one of {', '.join(DISC_DISTRACTOR_MODES)}"
            )
        self.task  # noqa: B018 - the task checks where its target may stand
        if self.demos < 1:
            raise ValueError(f"--demos must be at least 1, got {self.demos}")
        if self.test_trajectories < 0:
            raise ValueError(f"--test-trajectories must be >= 0, got {self.test_trajectories}")
        if not (16 <= self.width <= 1024 and 16 <= self.height <= 1024):
            raise ValueError(f"image size {self.width}x{self.height} must be 16..1024 per side")
        if not 1 <= self.supersample <= MAX_SUPERSAMPLE:
            raise ValueError(f"--supersample must be 1..{MAX_SUPERSAMPLE}, got {self.supersample}")
        if not 0.0 <= self.expert_noise <= MAX_NOISE:
            raise ValueError(
                f"--expert-noise must be in 0..{MAX_NOISE:g} (the noise's std as a multiple of "
                f"the label's norm), got {self.expert_noise}"
            )
        if self.seed < 0 or self.test_seed < 0:
            raise ValueError(f"seeds must be >= 0, got {self.seed} and {self.test_seed}")
        if self.seed == self.test_seed:
            raise ValueError(
                f"--seed and --test-seed are both {self.seed}: the test trajectories would be "
                "the demonstrations' episodes; choose different seeds"
            )

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.width, self.height, self.fov_deg)

    @property
    def task(self) -> Task:
        """The task the dataset's frames are rendered for (episode rules: the kind's)."""
        return Task.of_kind(
            self.task_kind, self.scene, self.intrinsics, self.supersample, self.target_placement,
            self.textures,
        )  # fmt: skip


def default_distractors(task_kind: str) -> str:
    """The distractor mode a task's datasets have unless asked otherwise: the reaching scenes'
    own distractors; none for disc insertion (the thesis's first disc dataset)."""
    return "none" if task_kind == DISC_INSERTION else GenerationConfig.distractors


def default_demos(task_kind: str) -> int:
    """How many demonstrations a task's datasets have unless asked otherwise: 150 for a
    reaching scene (the thesis), 39 for disc insertion (original code section 2)."""
    return disc_insertion.DEMONSTRATIONS if task_kind == DISC_INSERTION else GenerationConfig.demos


GENERATION_DEFAULTS = GenerationConfig()
"""The defaults of ``generate``, of the DataModule's generation options and of the benchmarks."""
