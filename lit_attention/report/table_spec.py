"""The terms the report's tables are specified in: a column fixes the scene, whether
training and test episodes had random distractors (chapter 9's "with distractors"; without
means the scene's own fixed ones, none for the disc task) and the training fraction; a row is
a model config's name (``configs/<name>.yaml``) or a model class, with the arguments its runs
must have been given.
"""

from __future__ import annotations

from dataclasses import dataclass

from lit_attention.sim.textures import TEXTURES

DISC_SCENE = "disc_insertion"


RANDOMISED = "random"  # the distractor mode of the thesis's "with distractors" (chapter 9)


def distractor_mode(scene: str, randomised: bool) -> str:
    """The distractor mode of chapter 9's "with" (random ones beside the scene's own) or
    "without": the scene's own fixed distractors, none for the disc task (a reaching scene
    emptied of them, ``none``, is neither)."""
    if randomised:
        return RANDOMISED
    return "none" if scene == DISC_SCENE else "scene"


@dataclass(frozen=True)
class Column:
    label: str
    scene: str
    randomised_training: bool = False
    randomised_test: bool = False
    train_fraction: float = 0.8

    @property
    def training_distractors(self) -> str:
        return distractor_mode(self.scene, self.randomised_training)

    @property
    def test_distractors(self) -> str:
        return distractor_mode(self.scene, self.randomised_test)


ROLLOUT_SELECTED = "_rollout_select"
"""The suffix of a model's closed-loop selection row: its runs kept the checkpoint with the
best validation-episode success instead of the best ``val/loss``
(``configs/overrides/select_on_rollouts.yaml``); the thesis's figure beside it is the one of
the model it selected on ``val/loss``."""


@dataclass(frozen=True)
class Row:
    model: str
    label: str
    thesis: tuple[float | None, ...]  # one per column; None where the thesis has none
    where: tuple[tuple[str, object], ...] = ()  # model arguments a run must have been given
    model_class: str | None = None  # match runs of this class, whatever their name, not model
    optional: bool = False  # beyond the thesis: drawn only where some run fills it


GIVEN = object()
"""A ``Row.where`` value: the argument was given any value but ``None``."""


@dataclass(frozen=True)
class TableSpec:
    key: str
    title: str
    columns: tuple[Column, ...]
    rows: tuple[Row, ...]
    reference: str | None  # the row every other is compared with (paired tests)
    metric: str | None = None  # a validation figure instead of the test success rate
    retest_of: str | None = None  # the table whose runs this one tests the other way (9.2: 9.1)


Protocol = tuple[str, float, str, int, str]
"""How a run's training data came (``Record.training_protocol``): fit or DAgger variant, DART
noise, target placement, render supersampling, textures."""

# behavioural cloning on the thesis's demonstrations, the target fixed, textures as by default
THESIS_PROTOCOL: Protocol = ("bc", 0.0, "fixed", 1, TEXTURES[0])


def dagger_protocol(definition: dict) -> str:
    """A DAgger run's protocol as its records name it (``dagger, warm start, beta 0.5``),
    from its definition's ``warm_start`` and ``beta``."""
    variant = ["dagger"] + (["warm start"] if definition.get("warm_start") else [])
    variant += [f"beta {definition['beta']:g}"] if definition.get("beta") else []
    return ", ".join(variant)
