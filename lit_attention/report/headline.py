"""The README's headline table: which runs it shows, under which training protocol, and the
thesis's figure where it has one (``report --readme``)."""

from __future__ import annotations

from dataclasses import dataclass

from lit_attention.report.table_spec import DISC_SCENE, THESIS_PROTOCOL, Column, Protocol
from lit_attention.sim.textures import TEXTURES

DART_04 = ("bc", 0.4, "fixed", 1, TEXTURES[0])
DAGGER_WARM_DART_04 = ("dagger, warm start", 0.4, "fixed", 1, TEXTURES[0])
RANDOM_PLACEMENT = ("bc", 0.0, "random", 1, TEXTURES[0])
RANDOM_PLACEMENT_DART_04 = ("bc", 0.4, "random", 1, TEXTURES[0])
RANDOM_PLACEMENT_DAGGER = ("dagger, warm start", 0.4, "random", 1, TEXTURES[0])


@dataclass(frozen=True)
class Headline:
    """A row of the README's headline table: one model trained and tested one way."""

    label: str
    model: str
    column: Column
    protocol: Protocol
    thesis: float | None
    page: str  # the documentation page that discusses it (from the repository's root)


_SCENE_1 = Column("Scene 1", "scene1")
_DISC = Column("disc insertion", DISC_SCENE)
_DRIFT, _TASKS = "docs/drift_correction.md", "docs/task.md"
HEADLINE = (
    Headline("CoordConv 32x24, Scene 1, thesis protocol", "attention_coord_32x24", _SCENE_1,
             THESIS_PROTOCOL, 89.0, "docs/scene1_results.md"),
    Headline("CoordConv 64x48, Scene 1, thesis protocol", "attention_coord_64x48", _SCENE_1,
             THESIS_PROTOCOL, 81.33, _DRIFT),
    Headline("CoordConv 32x24, Scene 1, DART 0.4 demonstrations", "attention_coord_32x24",
             _SCENE_1, DART_04, None, _DRIFT),
    Headline("CoordConv 32x24, Scene 1, DART 0.4, kept on validation rollouts",
             "attention_coord_32x24_rollout_select", _SCENE_1, DART_04, None, _DRIFT),
    Headline("CoordConv 64x48, Scene 1, DART 0.4", "attention_coord_64x48", _SCENE_1, DART_04,
             None, _DRIFT),
    Headline("Full image 128x96, Scene 1, DART 0.4", "full_128x96", _SCENE_1, DART_04, None,
             _DRIFT),
    Headline("CoordConv 32x24, Scene 1, DAgger from DART 0.4, warm start", "attention_coord_32x24",
             _SCENE_1, DAGGER_WARM_DART_04, None, _DRIFT),
    Headline("CoordConv 64x48, Scene 1, DAgger from DART 0.4, warm start", "attention_coord_64x48",
             _SCENE_1, DAGGER_WARM_DART_04, None, _DRIFT),
    Headline("Full image 128x96, Scene 1, DAgger from DART 0.4, warm start", "full_128x96",
             _SCENE_1, DAGGER_WARM_DART_04, None, _DRIFT),
    Headline("CoordConv 64x48, disc insertion, thesis protocol", "attention_coord_64x48", _DISC,
             THESIS_PROTOCOL, 83.67, _TASKS),
    Headline("Full image 128x96, disc insertion, thesis protocol", "full_128x96", _DISC,
             THESIS_PROTOCOL, 73.67, _TASKS),
    Headline("CoordConv 64x48, disc insertion, DART 0.4", "attention_coord_64x48", _DISC, DART_04,
             None, _TASKS),
    Headline("CoordConv 64x48, disc insertion, DAgger from DART 0.4, warm start",
             "attention_coord_64x48", _DISC, DAGGER_WARM_DART_04, None, _TASKS),
    Headline("CoordConv 32x24, Scene 1, target placed at random", "attention_coord_32x24",
             _SCENE_1, RANDOM_PLACEMENT, None, _TASKS),
    Headline("Full image 128x96, Scene 1, target placed at random", "full_128x96", _SCENE_1,
             RANDOM_PLACEMENT, None, _TASKS),
    Headline("CoordConv 32x24, Scene 1, target placed at random, DART 0.4",
             "attention_coord_32x24", _SCENE_1, RANDOM_PLACEMENT_DART_04, None, _TASKS),
    Headline("CoordConv 32x24, Scene 1, target placed at random, DAgger from DART 0.4, warm "
             "start", "attention_coord_32x24", _SCENE_1, RANDOM_PLACEMENT_DAGGER, None, _TASKS),
)  # fmt: skip
"""The README's headline table (``report --readme``): the thesis's figure where it has one."""
