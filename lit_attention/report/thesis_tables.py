"""The thesis's result tables as specifications: which runs fill each cell, and the thesis's
own figure beside it (success rates in %, the means of its three replications). The terms a
specification is written in are :mod:`lit_attention.report.table_spec`'s.
"""

from __future__ import annotations

from lit_attention.report.table_spec import (
    DISC_SCENE,
    GIVEN,
    ROLLOUT_SELECTED,
    Column,
    Row,
    TableSpec,
)

SCENES = ("scene1", "scene2", "scene3", "scene4", "scene5")


def _scene_columns(randomised_training: bool, randomised_test: bool) -> tuple[Column, ...]:
    return tuple(
        Column(f"Scene {i + 1}", scene, randomised_training, randomised_test)
        for i, scene in enumerate(SCENES)
    )


def _chapter_9(
    key: str, title: str, training: bool, test: bool, figures: dict, retest_of: str | None = None
) -> TableSpec:
    rows = tuple(
        Row(
            model,
            label,
            figures[model.removesuffix(ROLLOUT_SELECTED)],
            optional=model.endswith(ROLLOUT_SELECTED),
        )  # fmt: skip
        for model, label in CHAPTER_9_ROWS
    )
    columns = _scene_columns(training, test)
    return TableSpec(key, title, columns, rows, "full_128x96", retest_of=retest_of)


CHAPTER_9_MODELS = (
    ("relative_baseline", "Relative baseline"),
    ("full_128x96", "Full image 128x96"),
    ("attention_coord_64x48", "Attention Coord 64x48"),
    ("attention_coord_32x24", "Attention Coord 32x24"),
    ("keypoint_controller", "Spatial keypoint controller"),
)
KEPT_ON_ROLLOUTS = ("full_128x96", "attention_coord_64x48", "attention_coord_32x24")
"""The models whose closed-loop selection rows (beyond the thesis) the chapter 9 tables hold."""
CHAPTER_9_ROWS = CHAPTER_9_MODELS + tuple(
    (model + ROLLOUT_SELECTED, f"{label}, kept on validation rollouts")
    for model, label in CHAPTER_9_MODELS
    if model in KEPT_ON_ROLLOUTS
)
# Thesis tables 9.1-9.4, Scenes 1-5, for the rows above.
TABLE_9_1 = {
    "relative_baseline": (99.0, 100.0, 100.0, 99.67, 91.33),
    "full_128x96": (46.33, 61.67, 70.33, 49.67, 72.67),
    "attention_coord_64x48": (75.0, 80.67, 63.67, 50.0, 75.33),
    "attention_coord_32x24": (80.67, 86.67, 71.0, 68.0, 69.33),
    "keypoint_controller": (79.33, 57.0, 83.33, 86.33, 58.33),
}
TABLE_9_2 = {
    "relative_baseline": (99.0, 100.0, 100.0, 99.67, 91.33),
    "full_128x96": (36.0, 47.67, 21.33, 31.33, 65.67),
    "attention_coord_64x48": (74.33, 80.67, 62.67, 47.0, 73.67),
    "attention_coord_32x24": (80.0, 85.33, 72.0, 67.33, 69.33),
    "keypoint_controller": (63.33, 40.33, 14.0, 77.33, 43.67),
}
TABLE_9_3 = {
    "relative_baseline": (99.0, 99.33, 100.0, 100.0, 99.0),
    "full_128x96": (29.67, 48.33, 31.33, 29.67, 54.33),
    "attention_coord_64x48": (74.67, 75.33, 61.67, 42.33, 68.67),
    "attention_coord_32x24": (83.33, 80.0, 54.33, 58.67, 72.0),
    "keypoint_controller": (72.67, 81.33, 75.67, 85.67, 56.67),
}
TABLE_9_4 = {
    "relative_baseline": (99.0, 99.33, 100.0, 100.0, 99.0),
    "full_128x96": (34.33, 51.67, 39.0, 30.33, 57.33),
    "attention_coord_64x48": (75.67, 74.33, 59.33, 42.33, 72.33),
    "attention_coord_32x24": (84.33, 81.67, 52.67, 58.0, 70.33),
    "keypoint_controller": (78.67, 87.67, 79.0, 86.0, 61.33),
}

FRACTIONS = (0.8, 0.4, 0.2, 0.15, 0.1, 0.05)
FRACTION_COLUMNS = tuple(
    Column(f"{round(100 * f)}%", "scene1", train_fraction=f) for f in FRACTIONS
)
# Thesis table 5.1, its rows in its order: 80, 40, 20, 15, 10 and 5% of the data.
TABLE_5_1_ROWS = (
    ("relative_baseline", "Relative baseline", (98.33, 98.67, 65.33, 43.33, 16.33, 2.33)),
    ("full_128x96", "Full image 128x96", (37.0, 22.0, 16.33, 7.33, 4.33, 0.33)),
    ("full_128x96_coord", "Full image + Coord 128x96", (34.0, 22.67, 15.67, 4.67, 4.67, 0.33)),
    ("full_64x48", "Full image 64x48", (31.0, 16.0, 10.67, 4.33, 2.33, 0.0)),
    ("full_64x48_coord", "Full image + Coord 64x48", (31.33, 19.0, 13.67, 5.33, 1.67, 0.0)),
    ("attention_v1_64x48", "Attention V1 64x48", (71.0, 35.0, 10.67, 4.67, 2.67, 1.67)),
    ("attention_v2_64x48", "Attention V2 64x48", (69.0, 56.0, 31.33, 17.33, 8.33, 4.33)),
    ("attention_coord_64x48", "Attention Coord 64x48", (81.33, 60.67, 45.0, 25.0, 14.33, 3.67)),
    ("attention_tile_64x48", "Attention Tile 64x48", (75.0, 57.33, 31.33, 18.0, 11.67, 4.67)),
    ("full_32x24", "Full image 32x24", (22.67, 15.0, 7.67, 2.33, 2.67, 0.33)),
    ("full_32x24_coord", "Full image + Coord 32x24", (24.67, 15.33, 6.67, 2.33, 1.0, 0.0)),
    ("attention_v1_32x24", "Attention V1 32x24", (82.0, 57.67, 12.0, 9.0, 1.0, 1.33)),
    ("attention_v2_32x24", "Attention V2 32x24", (87.0, 68.0, 34.33, 27.0, 9.33, 3.33)),
    ("attention_coord_32x24", "Attention Coord 32x24", (89.0, 66.0, 45.0, 20.67, 13.33, 4.0)),
    ("attention_tile_32x24", "Attention Tile 32x24", (84.33, 62.67, 44.0, 24.0, 13.0, 4.67)),
)
TABLE_5_1 = TableSpec(
    "5.1",
    "Table 5.1: success rate (%) on Scene 1 by the fraction of the data trained on",
    FRACTION_COLUMNS,
    tuple(Row(model, label, thesis) for model, label, thesis in TABLE_5_1_ROWS),
    "full_128x96",
)
_COORD_32X24 = next(row for row in TABLE_5_1.rows if row.model == "attention_coord_32x24")

TABLE_5_2 = TableSpec(
    "5.2",
    "Table 5.2: positional encodings of the 32x24 CoordConv crop, success rate (%) on Scene 1 "
    "by the fraction of the data trained on",
    FRACTION_COLUMNS,
    (
        Row("attention_coord_32x24", "Attention Coord 32x24 (table 5.1)", _COORD_32X24.thesis),
        Row("attention_pe1_32x24", "PE L = 1", (81.0, 48.67, 23.0, 8.67, 7.33, 0.67)),
        Row("attention_pe2_32x24", "PE L = 2", (70.67, 34.0, 14.0, 5.33, 2.67, 0.67)),
        Row("attention_pe5_32x24", "PE L = 5", (48.67, 21.0, 5.0, 2.67, 3.33, 0.33)),
    ),
    "attention_coord_32x24",
)


DSAE_CLASS = "lit_attention.models.dsae.DeepSpatialAutoencoder"


def _dsae_row(label: str, weights: tuple[float, float, float], thesis: tuple) -> Row:
    names = ("reconstruction_weight", "slow_weight", "action_weight")
    return Row("dsae", label, thesis, tuple(zip(names, weights, strict=True)), DSAE_CLASS)


TABLE_6_1 = TableSpec(
    "6.1",
    "Table 6.1: the DSAE's keypoint closest to the target pixel (px, over the validation split; "
    "the thesis: its test split) by loss weighting and fraction of the data trained on",
    FRACTION_COLUMNS[:3],
    (
        _dsae_row("Target only (0, 0, 1)", (0.0, 0.0, 1.0), (11.68, 11.99, 13.15)),
        _dsae_row("Target and g_slow (0, 1, 1)", (0.0, 1.0, 1.0), (4.53, 5.04, 7.03)),
        _dsae_row("MSE only (1, 0, 0)", (1.0, 0.0, 0.0), (18.79, 20.03, 19.03)),
        _dsae_row("MSE and g_slow (1, 1, 0)", (1.0, 1.0, 0.0), (16.44, 18.83, 20.13)),
        _dsae_row("MSE, g_slow and target (0.01, 1, 1)", (0.01, 1.0, 1.0), (7.56, 12.75, 13.77)),
    ),
    None,
    metric="val/keypoint_min_distance_px",
)

SCENE_1 = (Column("Scene 1", "scene1"),)
TABLE_6_2 = TableSpec(
    "6.2",
    "Tables 6.2 and 6.3: controllers on a frozen DSAE's features (the thesis's DSAE: 64 "
    "keypoints, the default weighting; each run's own is in its config), success rate (%) on "
    "Scene 1",
    SCENE_1,
    (
        Row("full_128x96", "Full image 128x96 (table 5.1)", (37.0,)),
        Row("keypoint_controller", "Spatial keypoint controller (table 6.2)", (81.67,)),
        Row("heuristic_32x24", "Heuristic spatial location 32x24 (table 6.3)", (56.33,)),
    ),
    "full_128x96",
)
TABLE_7_1 = TableSpec(
    "7.1",
    "Table 7.1: recurrent controllers, success rate (%) on Scene 1",
    SCENE_1,
    (
        Row("recurrent_relative", "Recurrent baseline", (0.0,)),
        Row("recurrent_full_128x96", "Recurrent full image 128x96", (29.67,)),
        Row("recurrent_full_128x96_coord", "Recurrent full image + CoordConv 128x96", (28.33,)),
        Row("recurrent_coord_32x24", "Recurrent CoordConv attention 32x24", (66.0,)),
        Row("soft_mask", "Recurrent soft mask attention", (38.67,)),
        Row("soft_context", "Recurrent soft context attention", (71.67,)),
    ),
    "recurrent_full_128x96",
)


META_STN_CLASS = "lit_attention.models.meta_stn.MetaSTNPolicy"
RETRAINED_STN_CLASS = "lit_attention.models.meta_stn.RetrainedSTNPolicy"
META_STN_VARIANTS = {  # configs/meta_stn.yaml and the configs/meta/ files after it
    "meta_stn": ("MetaSTN", {"localisation": "cnn", "anneal": False}),
    "meta_stn_dsae": (
        "MetaSTN + DSAE features",
        {"localisation": "dsae", "guide_keypoint": None, "anneal": False},
    ),
    "meta_stn_dsae_guided": (
        "MetaSTN + DSAE + guided init",
        {"localisation": "dsae", "guide_keypoint": GIVEN, "anneal": False},
    ),
    "meta_stn_dsae_anneal": (
        "MetaSTN + DSAE + scale annealing",
        {"localisation": "dsae", "guide_keypoint": None, "anneal": True},
    ),
}
"""Each variant's label and the MetaSTN arguments that tell it apart, whatever a run was
called (a run of ``configs/meta/dsae_guided.yaml`` on other data may carry another name)."""
TABLE_8_1_FIGURES = (  # (config, scale, sampler, thesis (a) after meta-learning, (b) retrained)
    ("meta_stn", 0.5, "linearised", 27.0, 28.33),
    ("meta_stn_dsae", 0.5, "linearised", 49.67, 47.33),
    ("meta_stn_dsae_guided", 0.5, "linearised", 68.67, 66.0),
    ("meta_stn_dsae_anneal", 0.5, "linearised", 29.0, 44.0),
    ("meta_stn", 0.25, "linearised", 11.67, 12.33),
    ("meta_stn_dsae", 0.25, "linearised", 21.67, 32.0),
    ("meta_stn_dsae_guided", 0.25, "bilinear", 27.33, 44.0),
    ("meta_stn_dsae_guided", 0.25, "linearised", 35.0, 55.33),
    ("meta_stn_dsae_anneal", 0.25, "bilinear", 9.33, 34.33),
    ("meta_stn_dsae_anneal", 0.25, "linearised", 15.0, 32.67),
)


def _retrained_where(settings: dict) -> tuple[tuple[str, object], ...]:
    """A retrained run's ``Row.where`` for MetaSTN settings: its checkpoint records the
    MetaSTN's arguments under ``stn``."""
    return tuple((f"stn.{name}", value) for name, value in settings.items())


def _meta_stn_row(model: str, scale: float, sampler: str, thesis: float, retrained: bool) -> Row:
    """A table 8.1 row: the MetaSTN just after meta-learning (a), or the retraining stage on
    such a MetaSTN's transformer (b)."""
    label, settings = META_STN_VARIANTS[model]
    where = {**settings, "scale": scale, "sampler": sampler}
    if not retrained:
        return Row(model, f"{label}, scale {scale:g}, {sampler}, meta-learned (a)",
                   (thesis,), tuple(where.items()), META_STN_CLASS)  # fmt: skip
    return Row("meta_stn_retrained", f"{label}, scale {scale:g}, {sampler}, retrained (b)",
               (thesis,), _retrained_where(where), RETRAINED_STN_CLASS)  # fmt: skip


TABLE_8_1 = TableSpec(
    "8.1",
    "Table 8.1: MetaSTN controllers just after meta-learning (a) and retrained on their "
    "transformer (b), success rate (%) on Scene 1",
    SCENE_1,
    tuple(
        _meta_stn_row(model, scale, sampler, figures[stage], retrained=bool(stage))
        for model, scale, sampler, *figures in TABLE_8_1_FIGURES
        for stage in (0, 1)
    ),
    None,
)

DISC_COLUMNS = (
    Column("trained w/o, tested w/o", DISC_SCENE, False, False),
    Column("trained w/o, tested w/", DISC_SCENE, False, True),
    Column("trained w/, tested w/o", DISC_SCENE, True, False),
    Column("trained w/, tested w/", DISC_SCENE, True, True),
)


def _retrained_guided_row(scale: float, thesis: tuple[float, ...]) -> Row:
    """A table 9.5 row: the retraining stage on a MetaSTN + DSAE + guided init of ``scale``
    (either sampler)."""
    settings = {**META_STN_VARIANTS["meta_stn_dsae_guided"][1], "scale": scale}
    return Row("meta_stn_retrained", f"MetaSTN + DSAE + guided, scale {scale:g}, retrained (R)",
               thesis, _retrained_where(settings), RETRAINED_STN_CLASS)  # fmt: skip


TABLE_9_5 = TableSpec(
    "9.5",
    "Table 9.5: disc insertion, success rate (%) trained and tested with and without random "
    "distractors",
    DISC_COLUMNS,
    (
        Row("full_128x96", "Full image 128x96", (73.67, 67.67, 70.0, 64.33)),
        Row("attention_coord_64x48", "Attention Coord 64x48", (83.67, 83.67, 81.0, 79.67)),
        Row("attention_coord_32x24", "Attention Coord 32x24", (83.0, 82.33, 94.0, 93.67)),
        Row("keypoint_controller", "Spatial keypoint controller", (85.67, 53.67, 96.0, 91.33)),
        Row("soft_context", "Recurrent weighted context vectors", (86.0, 72.33, 88.33, 83.67)),
        # The thesis's row label is lost in its text; its figures sit where table 9.1 has
        # "+ DSAE + Guide (64x48) R", so it is read as that row.
        _retrained_guided_row(0.5, (76.67, 62.67, 82.0, 82.0)),
        _retrained_guided_row(0.25, (53.0, 42.33, 61.67, 61.0)),
    ),
    "full_128x96",
)

COSTS = {  # thesis table 9.6: training time (min), inference time (ms), parameters (GTX 1080)
    "relative_baseline": ("Relative baseline", 2, 1, "5K"),
    "full_128x96": ("Full image 128x96", 7, 6, "266K"),
    "full_128x96_coord": ("Full image + Coord 128x96", 8, 5, "269K"),
    "attention_coord_64x48": ("Attention Coord 64x48", 3, 3, "151K"),
    "attention_coord_32x24": ("Attention Coord 32x24", 2, 4, "128K"),
    "attention_tile_32x24": ("Attention Tile 32x24", 2, 9, "126K"),
    "dsae": ("DSAE (64 features)", 37, 6, "1.063M"),
    "keypoint_controller": ("Spatial keypoint controller", 40, 9, "1.076M"),
    "heuristic_64x48": ("Heuristic spatial location 64x48", 79, 9, "1.214M"),
    "heuristic_32x24": ("Heuristic spatial location 32x24", 79, 10, "1.191M"),
    "recurrent_coord_32x24": ("Recurrent attention Coord 32x24", 2, 11, "132K"),
    "soft_context": ("Recurrent weighted context vectors", 7, 5, "3.694M"),
    "soft_mask": ("Recurrent mask", 4, 5, "3.691M"),
    "meta_stn": ("MetaSTN 64x48", 11, 9, "279K"),
}
"""Table 9.6 (the thesis's keypoint controller and MetaSTN times include their DSAE's)."""

TABLES: dict[str, TableSpec] = {
    table.key: table
    for table in (
        TABLE_5_1,
        TABLE_5_2,
        TABLE_6_1,
        TABLE_6_2,
        TABLE_7_1,
        TABLE_8_1,
        _chapter_9("9.1", "Table 9.1: trained without distractors, tested without", False,
                   False, TABLE_9_1),
        _chapter_9("9.2", "Table 9.2: trained without distractors, tested with random ones",
                   False, True, TABLE_9_2, retest_of="9.1"),
        _chapter_9("9.3", "Table 9.3: trained with random distractors, tested with them", True,
                   True, TABLE_9_3),
        _chapter_9("9.4", "Table 9.4: trained with random distractors, tested without", True,
                   False, TABLE_9_4, retest_of="9.3"),
        TABLE_9_5,
    )
}  # fmt: skip
COSTS_TABLE = "9.6"  # parameters and times, one row per model: rendered apart from TABLES
REPORT_TABLES = (*TABLES, COSTS_TABLE)
TABLE_ALIASES = {"6.3": "6.2"}  # table 6.2's spec renders the thesis's tables 6.2 and 6.3
"""Every table `report --table` can name."""
