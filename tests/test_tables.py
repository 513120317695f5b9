"""``lit-attention report``: the thesis's tables from result files, cells never filled in."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

from lit_attention.cli import main
from lit_attention.report.records import load_records
from lit_attention.report.tables import write_report


def _generator(scene: str = "scene1", distractors: str = "scene", noise: float = 0.0) -> dict:
    return {"scene": scene, "distractors": distractors, "expert_noise": noise}


def write_run(
    folder: Path,
    model: str,
    seed: int,
    wins: list[bool],
    generator: dict | None = None,
    test_distractors: str = "dataset",
    name: str = "result.json",
    with_training: bool = True,
    data: str = "data/d",
    starts: list[float] | None = None,
    override: str = "rollouts_after_fit_only",
    tested_on: dict | None = None,
) -> Path:
    """A run folder as a grid cell leaves it: its config.yaml and one result file."""
    folder.mkdir(parents=True, exist_ok=True)
    config = {
        "seed_everything": seed,
        "trainer": {"logger": {"init_args": {"name": f"{model}+{override}"}}},
        "data": {"init_args": {"root": "data/d", "train_fraction": 0.8}},
    }
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    episodes = [{"success": w} for w in wins]
    for episode, yaw in zip(episodes, starts or [], strict=False):
        episode |= {"start_yaw": yaw, "distances": [0.5 + yaw, 0.01]}
    result = {
        "data": data,
        "test_seed": None,
        "test_distractors": test_distractors,
        "success_rate": sum(wins) / len(wins),
        "episodes": episodes,
    }
    if with_training:
        result["training"] = {"train_fraction": 0.8, "generator": generator or _generator()}
    if tested_on is not None:
        result["tested_on"] = tested_on
    (folder / name).write_text(json.dumps(result))
    return folder / name


def test_a_cell_holds_its_seeds_with_the_pooled_interval_beside_the_thesis(tmp_path):
    for seed, wins in enumerate([[True] * 8 + [False] * 2, [True] * 6 + [False] * 4]):
        write_run(tmp_path / "r" / f"coord/seed{seed}", "attention_coord_32x24", seed, wins)
    (path,) = [p for p in write_report([tmp_path / "r"], tmp_path / "out", ["9.1"], log=print)
               if p.name == "table_9_1.md"]  # fmt: skip
    lines = path.read_text().splitlines()
    row = next(line for line in lines if line.startswith("| Attention Coord 32x24 |"))
    cells = [c.strip() for c in row.split("|")[2:-1]]
    assert cells[0] == "70.0 +/- 10.0 (n 2) 14/20 [48, 85]"  # Scene 1
    assert cells[1:] == ["-"] * 4  # Scenes 2-5: not run, never filled
    thesis = lines[lines.index(row) + 1]
    assert thesis.startswith("| *thesis* | 80.67 | 86.67 | 71 | 68 | 69.33 |")
    assert "| Full image 128x96 | - | - | - | - | - |" in lines


def test_rows_on_the_same_trajectories_get_a_paired_test(tmp_path):
    crop = [True] * 18 + [False] * 2
    full = [True] * 8 + [False] * 12
    for seed in (0, 1):
        write_run(tmp_path / f"c{seed}", "attention_coord_32x24", seed, crop)
        write_run(tmp_path / f"f{seed}", "full_128x96", seed, full)
    text = tmp_path / "out" / "table_9_1.md"
    write_report([tmp_path], tmp_path / "out", ["9.1"])
    paired = [line for line in text.read_text().splitlines() if "McNemar" in line]
    assert len(paired) == 1
    assert (
        "Scene 1: Attention Coord 32x24 minus Full image 128x96: +50.0 points over 40"
        in (paired[0])
    )
    assert "(significant at 0.05)" in paired[0]


def test_a_paired_test_pairs_episodes_of_the_same_seed_only(tmp_path):
    """Seed 0 of the crop against seed 0 of the full image; the crop's seed 1 and the full
    image's seed 2 have no partner and stay out of the test."""
    crop, full = [True] * 18 + [False] * 2, [True] * 8 + [False] * 12
    write_run(tmp_path / "c0", "attention_coord_32x24", 0, crop)
    write_run(tmp_path / "c1", "attention_coord_32x24", 1, [False] * 20)
    write_run(tmp_path / "f0", "full_128x96", 0, full)
    write_run(tmp_path / "f2", "full_128x96", 2, [True] * 20)
    write_report([tmp_path], tmp_path / "out", ["9.1"])
    text = (tmp_path / "out" / "table_9_1.md").read_text()
    (paired,) = [line for line in text.splitlines() if "McNemar" in line]
    assert "+50.0 points over 20 paired episodes (seeds 0)" in paired, paired


def test_closed_loop_selection_is_a_row_beside_the_crop_it_selects_for(tmp_path):
    write_run(tmp_path / "s0", "attention_coord_32x24_rollout_select", 0, [True] * 9 + [False])
    write_report([tmp_path], tmp_path / "out", ["9.1"])
    lines = (tmp_path / "out" / "table_9_1.md").read_text().splitlines()
    label = "| Attention Coord 32x24, kept on validation rollouts |"
    row = next(line for line in lines if line.startswith(label))
    assert row.startswith(f"{label} 90.0 +/- 0.0 (n 1) 9/10")
    assert lines[lines.index(row) + 1].startswith("| *thesis* | 80.67 | 86.67 |")  # the crop's


def test_a_run_kept_on_rollouts_by_the_override_goes_to_its_models_closed_loop_row(tmp_path):
    override = yaml.safe_load(Path("configs/overrides/select_on_rollouts.yaml").read_text())
    write_run(tmp_path / "val", "full_128x96", 0, [True] * 4 + [False] * 6)
    write_run(tmp_path / "rollouts", "full_128x96", 0, [True] * 7 + [False] * 3)
    config = yaml.safe_load((tmp_path / "rollouts/config.yaml").read_text())
    config["trainer"]["callbacks"] = override["trainer"]["callbacks"]
    (tmp_path / "rollouts/config.yaml").write_text(yaml.safe_dump(config))
    write_report([tmp_path], tmp_path / "out", ["9.1"])
    lines = (tmp_path / "out" / "table_9_1.md").read_text().splitlines()
    assert any(line.startswith("| Full image 128x96 | 40.0 +/- 0.0 (n 1)") for line in lines)
    label = "| Full image 128x96, kept on validation rollouts |"
    row = next(line for line in lines if line.startswith(label))
    assert row.startswith(f"{label} 70.0 +/- 0.0 (n 1) 7/10")
    assert lines[lines.index(row) + 1].startswith("| *thesis* | 46.33 | 61.67 |")  # its model's
    assert not any("Coord 64x48, kept on validation rollouts" in line for line in lines)  # unrun


def test_a_fits_own_config_with_the_override_names_the_closed_loop_row(tmp_path, capsys):
    configs = ["configs/attention_coord_64x48.yaml", "configs/overrides/select_on_rollouts.yaml"]
    with pytest.raises(SystemExit):  # LightningCLI exits after printing
        main(["fit", *(a for c in configs for a in ("--config", c)), "--print_config"])
    write_run(tmp_path / "run", "unused", 0, [True])
    (tmp_path / "run/config.yaml").write_text(capsys.readouterr().out)  # as a fit saves it
    (record,), _ = load_records([tmp_path])
    assert record.model == "attention_coord_64x48_rollout_select"


def test_results_pair_by_their_episodes_starts_not_by_where_their_data_lay(tmp_path):
    """Copies of one dataset on two machines give the same test episodes: they pair. Other
    starts under the same path do not."""
    crop, full = [True] * 9 + [False], [False] * 9 + [True]
    starts = [0.1 * i for i in range(10)]
    write_run(tmp_path / "a/c", "attention_coord_32x24", 0, crop, data="/m1/d", starts=starts)
    write_run(tmp_path / "a/f", "full_128x96", 0, full, data="/m2/d", starts=starts)
    write_run(tmp_path / "b/c", "attention_coord_32x24", 0, crop, data="/m1/d", starts=starts)
    moved = [s + 0.5 for s in starts]
    write_run(tmp_path / "b/f", "full_128x96", 0, full, data="/m1/d", starts=moved)
    for folder in ("a", "b"):
        write_report([tmp_path / folder], tmp_path / folder / "out", ["9.1"])
    paired = {
        folder: [
            line
            for line in (tmp_path / folder / "out" / "table_9_1.md").read_text().splitlines()
            if "McNemar" in line
        ]
        for folder in ("a", "b")
    }
    assert len(paired["a"]) == 1 and "+80.0 points over 10" in paired["a"][0]
    assert paired["b"] == []


def test_chapter_tables_hold_their_families_against_their_own_reference(tmp_path):
    """Table 7.1 compares the recurrent families with the recurrent full image; tables 5.2 and
    6.2 take the crop and the full image from their chapters' runs."""
    for seed in (0, 1):
        write_run(tmp_path / f"s{seed}", "soft_context", seed, [True] * 15 + [False] * 5)
        write_run(tmp_path / f"r{seed}", "recurrent_full_128x96", seed, [True] * 5 + [False] * 15)
    write_run(tmp_path / "k", "keypoint_controller", 0, [True, False])
    write_report([tmp_path], tmp_path / "out", ["5.2", "6.2", "7.1"])
    table_7_1 = (tmp_path / "out" / "table_7_1.md").read_text().splitlines()
    row = next(line for line in table_7_1 if line.startswith("| Recurrent soft context"))
    assert "75.0 +/- 0.0 (n 2) 30/40" in row
    assert table_7_1[table_7_1.index(row) + 1] == "| *thesis* | 71.67 |"
    paired = [line for line in table_7_1 if "McNemar" in line]
    assert len(paired) == 1 and "minus Recurrent full image 128x96: +50.0 points" in paired[0]
    table_6_2 = (tmp_path / "out" / "table_6_2.md").read_text()
    assert "| Spatial keypoint controller (table 6.2) | 50.0 +/- 0.0 (n 1)" in table_6_2
    table_5_2 = (tmp_path / "out" / "table_5_2.md").read_text()
    assert "| PE L = 1 | - | - | - | - | - | - |" in table_5_2
    assert "| *thesis* | 81 | 48.67 | 23 | 8.67 | 7.33 | 0.67 |" in table_5_2


def _dsae_run(folder: Path, seed: int, weights: tuple, distance: float) -> None:
    """A DSAE's run folder: its config and the result.json of its best checkpoint's figures."""
    folder.mkdir(parents=True)
    names = ("reconstruction_weight", "slow_weight", "action_weight")
    config = {
        "seed_everything": seed,
        "model": {
            "class_path": "lit_attention.models.dsae.DeepSpatialAutoencoder",
            "init_args": {"keypoints": 16, **dict(zip(names, weights, strict=True))},
        },
        "trainer": {"logger": {"init_args": {"name": f"dsae_seed{seed}"}}},  # any name
        "data": {"init_args": {"root": "data/d", "train_fraction": 0.8}},
    }
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    result = {
        "data": "data/d",
        "figures": {"val/loss": 0.1, "val/keypoint_min_distance_px": distance},
        "training": {"train_fraction": 0.8, "generator": _generator()},
    }
    (folder / "result.json").write_text(json.dumps(result))


def test_table_6_1_holds_each_weightings_keypoint_distance(tmp_path):
    for seed, distance in enumerate([4.0, 6.0]):
        _dsae_run(tmp_path / f"a{seed}", seed, (0.0, 1.0, 1.0), distance)
    _dsae_run(tmp_path / "b", 0, (1.0, 0.0, 0.0), 17.5)
    write_run(tmp_path / "c", "attention_coord_32x24", 0, [True, False])  # not a DSAE's
    write_report([tmp_path], tmp_path / "out", ["6.1"])
    lines = (tmp_path / "out" / "table_6_1.md").read_text().splitlines()
    row = next(line for line in lines if line.startswith("| Target and g_slow (0, 1, 1) |"))
    assert row == "| Target and g_slow (0, 1, 1) | 5.00 +/- 1.00 (n 2) | - | - |"
    assert lines[lines.index(row) + 1] == "| *thesis* | 4.53 | 5.04 | 7.03 |"
    assert "| MSE only (1, 0, 0) | 17.50 +/- 0.00 (n 1) | - | - |" in lines
    assert "| Target only (0, 0, 1) | - | - | - |" in lines
    assert not any("McNemar" in line for line in lines)


def test_the_headline_table_goes_between_the_readmes_markers(tmp_path):
    dart = _generator(noise=0.4)
    for seed, wins in enumerate([[True] * 3 + [False], [True] * 2 + [False] * 2]):
        write_run(tmp_path / "r" / f"s{seed}", "attention_coord_32x24", seed, wins, dart)
    readme = tmp_path / "README.md"
    readme.write_text(
        "# Title\n\n<!-- report: headline -->\nold\n<!-- /report: headline -->\nend\n"
    )
    write_report([tmp_path / "r"], tmp_path / "docs" / "results", ["9.1"], readme=readme)
    text = readme.read_text()
    assert text.startswith("# Title\n\n<!-- report: headline -->\n| what |") and "old" not in text
    assert text.endswith("<!-- /report: headline -->\nend\n")
    row = next(line for line in text.splitlines() if "Scene 1, DART 0.4 demonstrations" in line)
    assert "| 62.5 (75, 50) | 5/8 [31, 86] | - |" in row
    assert "| Full image 128x96, Scene 1, DART 0.4 |" not in text  # not run: no row, named
    (unfilled,) = [line for line in text.splitlines() if line.startswith("No record yet")]
    assert "Full image 128x96, Scene 1, DART 0.4 ([drift correction](" in unfilled
    headline = (tmp_path / "docs" / "results" / "headline.md").read_text()
    assert "| 62.5 (75, 50) |" in headline


def test_a_readme_without_the_markers_is_refused_before_anything_is_written(tmp_path, capsys):
    write_run(tmp_path / "r", "full_128x96", 0, [True])
    readme = tmp_path / "README.md"
    readme.write_text("# no markers\n")
    out = tmp_path / "o"
    assert main(["report", str(tmp_path / "r"), "--out", str(out), "--readme", str(readme)]) == 2
    (error,) = capsys.readouterr().err.strip().splitlines()
    assert "needs one <!-- report: headline --> line" in error
    assert not out.exists() and readme.read_text() == "# no markers\n"


META_STN = "lit_attention.models.meta_stn.MetaSTNPolicy"
RETRAINED_STN = "lit_attention.models.meta_stn.RetrainedSTNPolicy"


def _with_model(path: Path, class_path: str, init_args: dict) -> None:
    """Give a run's config.yaml the model section a fit's own config has."""
    config = yaml.safe_load((path.parent / "config.yaml").read_text())
    config["model"] = {"class_path": class_path, "init_args": init_args}
    (path.parent / "config.yaml").write_text(yaml.safe_dump(config))


def _meta_stn(scale: float, localisation: str = "cnn", guide: int | None = None) -> dict:
    return {"scale": scale, "sampler": "linearised", "localisation": localisation,
            "guide_keypoint": guide, "anneal": False}  # fmt: skip


def test_table_8_1_tells_the_scales_of_one_config_apart(tmp_path):
    for folder, scale, wins in (("half", 0.5, [True, True]), ("quarter", 0.25, [True, False])):
        _with_model(write_run(tmp_path / folder, "meta_stn", 0, wins), META_STN, _meta_stn(scale))
    write_report([tmp_path], tmp_path / "out", ["8.1"])
    lines = (tmp_path / "out" / "table_8_1.md").read_text().splitlines()
    half, quarter = "100.0 +/- 0.0 (n 1) 2/2 [34, 100]", "50.0 +/- 0.0 (n 1) 1/2 [9, 91]"
    assert f"| MetaSTN, scale 0.5, linearised, meta-learned (a) | {half} |" in lines
    assert f"| MetaSTN, scale 0.25, linearised, meta-learned (a) | {quarter} |" in lines


def test_table_8_1_finds_a_variant_by_its_settings_and_its_retraining_by_its_transformer(
    tmp_path,
):
    guided = _meta_stn(0.5, "dsae", guide=2)
    meta = write_run(tmp_path / "meta", "meta_stn_guided_on_other_data", 0, [True, False])
    _with_model(meta, META_STN, guided)
    plain = write_run(tmp_path / "plain", "meta_stn_dsae", 0, [False, False])
    _with_model(plain, META_STN, _meta_stn(0.5, "dsae"))
    retrained = write_run(tmp_path / "retrained", "meta_stn_retrained", 0, [True, True])
    _with_model(retrained, RETRAINED_STN, {"lr": 1e-4, "stn": guided})
    write_report([tmp_path], tmp_path / "out", ["8.1"])
    lines = (tmp_path / "out" / "table_8_1.md").read_text().splitlines()
    rows = [line.strip("| ").split(" | ") for line in lines if line.startswith("| MetaSTN")]
    cells = {label: cell for label, cell in rows}
    name = "MetaSTN + DSAE + guided init, scale 0.5, linearised"
    assert cells[f"{name}, meta-learned (a)"] == "50.0 +/- 0.0 (n 1) 1/2 [9, 91]"
    assert cells[f"{name}, retrained (b)"] == "100.0 +/- 0.0 (n 1) 2/2 [34, 100]"
    assert cells["MetaSTN + DSAE features, scale 0.5, linearised, meta-learned (a)"].startswith(
        "0.0 +/- 0.0 (n 1) 0/2"
    )
    assert cells["MetaSTN, scale 0.5, linearised, meta-learned (a)"] == "-"
    assert cells[f"{name.replace('0.5', '0.25')}, retrained (b)"] == "-"


def test_table_9_5_tells_the_retrained_transformers_scales_apart(tmp_path):
    disc = _generator("disc_insertion", "none")
    for folder, scale, wins in (("half", 0.5, [True, True]), ("quarter", 0.25, [False, True])):
        path = write_run(tmp_path / folder, "meta_stn_retrained", 0, wins, disc)
        _with_model(path, RETRAINED_STN, {"lr": 1e-4, "stn": None})
        stn = {**_meta_stn(scale, "dsae", guide=3), "sampler": "bilinear"}  # from its checkpoint
        if folder == "half":  # a resumed fit: hparams.yaml holds what it inherited
            (path.parent / "hparams.yaml").write_text(yaml.safe_dump({"lr": 1e-4, "stn": stn}))
            continue
        # A fresh fit: hparams.yaml holds the constructor's None; only the checkpoint has it.
        (path.parent / "hparams.yaml").write_text(yaml.safe_dump({"lr": 1e-4, "stn": None}))
        checkpoint = path.parent / "checkpoints" / "best-epoch=3.ckpt"
        checkpoint.parent.mkdir()
        torch.save({"hyper_parameters": {"lr": 1e-4, "stn": stn}}, checkpoint)
        result = json.loads(path.read_text())
        result["checkpoint"] = str(checkpoint.relative_to(tmp_path))  # as run from tmp_path
        path.write_text(json.dumps(result))
    write_report([tmp_path], tmp_path / "out", ["9.5"])
    lines = (tmp_path / "out" / "table_9_5.md").read_text().splitlines()
    half = next(line for line in lines if "scale 0.5, retrained" in line)
    quarter = next(line for line in lines if "scale 0.25, retrained" in line)
    assert "| 100.0 +/- 0.0 (n 1) 2/2 [34, 100] | - |" in half
    assert "| 50.0 +/- 0.0 (n 1) 1/2 [9, 91] | - |" in quarter


def test_every_tables_rows_have_labels_of_their_own():
    from lit_attention.report.thesis_tables import TABLES

    for table in TABLES.values():  # the figures' curves are keyed by row label
        labels = [row.label for row in table.rows]
        assert len(set(labels)) == len(labels), table.key
        assert all(len(row.thesis) == len(table.columns) for row in table.rows), table.key


def test_a_random_placement_is_a_table_of_its_own(tmp_path):
    placed = {**_generator(), "target_placement": "random"}
    write_run(tmp_path / "a", "full_128x96", 0, [True, False], placed)
    write_report([tmp_path], tmp_path / "out", ["9.1", "9.5"])
    thesis, placed_table = (tmp_path / "out" / "table_9_1.md").read_text().split("## Table")[1:]
    assert "| Full image 128x96 | - |" in thesis
    assert "target placement random" in placed_table and "50.0 +/- 0.0 (n 1)" in placed_table
    disc = (tmp_path / "out" / "table_9_5.md").read_text()  # no disc run: no random-placement copy
    assert disc.count("## Table 9.5") == 1 and "thesis's demonstrations" in disc


def test_a_supersampled_render_is_a_table_of_its_own(tmp_path):
    write_run(tmp_path / "a", "full_128x96", 0, [True, False], {**_generator(), "supersample": 5})
    write_run(tmp_path / "b", "full_128x96", 0, [True, True], {**_generator(), "supersample": 1})
    write_report([tmp_path], tmp_path / "out", ["9.1"])
    thesis, rendered = (tmp_path / "out" / "table_9_1.md").read_text().split("## Table")[1:]
    assert "| Full image 128x96 | 100.0 +/- 0.0 (n 1)" in thesis
    assert "rendered at 5x and area-resized" in rendered and "50.0 +/- 0.0 (n 1)" in rendered


def test_settings_choose_the_column_and_drift_correction_its_own_table(tmp_path):
    random = _generator(distractors="random")
    write_run(tmp_path / "a", "full_128x96", 0, [True, False], random)  # table 9.3
    write_run(tmp_path / "a", "full_128x96", 0, [True, True], random, "scene", "result_scene.json")
    write_run(tmp_path / "b", "full_128x96", 0, [False, False], _generator(noise=0.4))
    write_run(tmp_path / "c", "full_128x96", 0, [True, True], test_distractors="random")  # 9.2
    write_report([tmp_path], tmp_path / "out", ["9.2", "9.3", "9.4"])
    out = tmp_path / "out"
    assert "| Full image 128x96 | 50.0 +/- 0.0 (n 1) 1/2" in (out / "table_9_3.md").read_text()
    assert "| Full image 128x96 | 100.0 +/- 0.0 (n 1) 2/2" in (out / "table_9_4.md").read_text()
    assert "| Full image 128x96 | 100.0 +/- 0.0 (n 1) 2/2" in (out / "table_9_2.md").read_text()
    write_report([tmp_path], tmp_path / "o2", ["9.1"])
    table_9_1 = (tmp_path / "o2" / "table_9_1.md").read_text()
    thesis, dart = table_9_1.split("## Table 9.1")[1:]
    assert "| Full image 128x96 | - |" in thesis
    assert "behavioural cloning on DART 0.4 demonstrations" in dart
    assert "0.0 +/- 0.0 (n 1) 0/2" in dart


def test_a_reaching_scene_emptied_of_its_distractors_is_in_no_chapter_9_column(tmp_path):
    random = _generator(distractors="random")
    write_run(tmp_path / "a", "full_128x96", 0, [True, True], random, "none", "result_none.json")
    write_run(tmp_path / "a", "full_128x96", 0, [False, True], random, "scene", "result_scene.json")
    write_run(tmp_path / "b", "full_128x96", 1, [True, True], _generator(distractors="none"))
    write_report([tmp_path], tmp_path / "out", ["9.1", "9.4"])
    assert "| Full image 128x96 | - |" in (tmp_path / "out" / "table_9_1.md").read_text()
    table_9_4 = (tmp_path / "out" / "table_9_4.md").read_text()
    assert "| Full image 128x96 | 50.0 +/- 0.0 (n 1) 1/2" in table_9_4  # the scene's own


def test_a_class_matched_row_keeps_closed_loop_selection_apart(tmp_path):
    guided = _meta_stn(0.5, "dsae", guide=2)
    for folder, name, wins in (("a", "meta_stn_x_rollout_select", [True, True]),
                               ("b", "meta_stn_x", [True, False])):  # fmt: skip
        _with_model(write_run(tmp_path / folder, name, 0, wins), META_STN, guided)
    write_report([tmp_path], tmp_path / "out", ["8.1"])
    text = (tmp_path / "out" / "table_8_1.md").read_text()
    assert "| MetaSTN + DSAE + guided init, scale 0.5, linearised, meta-learned (a) | 50.0" in text
    assert "meta_stn_x_rollout_select" in (tmp_path / "out" / "index.md").read_text()


def test_an_older_result_is_read_through_its_training_datasets_manifest(tmp_path):
    write_run(tmp_path / "grid/runs/x", "full_128x96", 3, [True], with_training=False)
    (records, skipped) = load_records([tmp_path / "grid/runs"])
    assert records == [] and len(skipped) == 1  # its dataset is not here
    elsewhere = tmp_path / "elsewhere"
    (elsewhere / "data/d").mkdir(parents=True)
    (elsewhere / "data/d/manifest.json").write_text(json.dumps({"generator": _generator()}))
    (records, skipped) = load_records([tmp_path / "grid/runs"], data_root=elsewhere)
    assert [(r.model, r.seed, r.scene) for r in records] == [("full_128x96", 3, "scene1")]
    (elsewhere / "data").rename(tmp_path / "grid/data")  # beside the folder the grid ran in
    (records, _) = load_records([tmp_path / "grid/runs"])
    assert [r.seed for r in records] == [3]


def test_a_test_on_another_dataset_is_filed_under_what_it_tested(tmp_path):
    random = {"generator": _generator(distractors="random"), "episode_steps": 29}
    write_run(tmp_path / "a", "attention_coord_32x24", 0, [True], tested_on=random, data="data/r")
    scene3 = {"generator": _generator(scene="scene3"), "episode_steps": 29}
    write_run(tmp_path / "b", "attention_coord_32x24", 1, [True], tested_on=scene3, data="data/3")
    (records, _) = load_records([tmp_path])
    tested = [(r.scene, r.train_distractors, r.test_distractors) for r in records]
    assert tested == [("scene1", "scene", "random"), ("scene1", "scene", "scene on scene3")]


def test_an_older_test_on_another_dataset_is_told_by_that_datasets_manifest(tmp_path):
    path = write_run(tmp_path / "a", "attention_coord_32x24", 0, [True], data="data/r")
    result = json.loads(path.read_text())
    result["training"]["data"] = "data/d"  # trained there, tested on data/r
    path.write_text(json.dumps(result))
    assert load_records([tmp_path / "a"]) == ([], [path])  # what it tested is not here
    (tmp_path / "data/r").mkdir(parents=True)
    manifest = {"generator": _generator(distractors="random")}
    (tmp_path / "data/r/manifest.json").write_text(json.dumps(manifest))
    assert load_records([tmp_path / "a"])[0][0].test_distractors == "random"


def test_tests_that_rolled_out_other_episodes_never_pair(tmp_path):
    own = {"generator": _generator(), "episode_steps": 29}
    write_run(tmp_path / "r", "attention_coord_32x24", 0, [True], tested_on=own)
    write_run(tmp_path / "r", "attention_coord_32x24", 0, [True], None, "scene",
              name="result_scene.json", tested_on=own)  # fmt: skip
    write_run(tmp_path / "longer", "attention_coord_32x24", 0, [True], tested_on=own)
    longer = json.loads((tmp_path / "longer/result.json").read_text()) | {"steps": 60}
    (tmp_path / "longer/result.json").write_text(json.dumps(longer))
    on_random = {"generator": _generator(distractors="random"), "episode_steps": 29}
    write_run(tmp_path / "six", "attention_coord_32x24", 0, [True], on_random["generator"],
              "random", tested_on=on_random)  # fmt: skip
    records = {r.path.relative_to(tmp_path).as_posix(): r for r in load_records([tmp_path])[0]}
    own, fresh = records["r/result.json"], records["r/result_scene.json"]
    assert own.test_distractors == fresh.test_distractors == "scene"  # one condition ...
    assert own.trajectories != fresh.trajectories  # ... on other distractor layouts
    assert records["longer/result.json"].test_distractors == "scene, 60 steps"
    assert records["six/result.json"].test_distractors == "random, three more"


def test_a_run_tested_with_and_without_distractors_is_paired_with_itself(tmp_path):
    for seed in (0, 1):
        folder = tmp_path / f"coord/seed{seed}"
        write_run(folder, "attention_coord_32x24", seed, [True] * 9 + [False], starts=[0.1] * 10)
        write_run(folder, "attention_coord_32x24", seed, [True] * 5 + [False] * 5, None, "random",
                  name="result_random.json", starts=[0.1] * 10)  # fmt: skip
    write_run(tmp_path / "other", "attention_coord_32x24", 2, [True] * 10, None, "random",
              starts=[0.1] * 10)  # fmt: skip
    write_report([tmp_path], tmp_path / "out", ["9.2"], log=print)
    text = (tmp_path / "out" / "table_9_2.md").read_text()
    (line,) = [line for line in text.splitlines() if "its runs in table 9.1" in line]
    assert line.startswith("- Scene 1: Attention Coord 32x24 minus its runs in table 9.1: -40.0")
    assert "over 20 paired episodes (seeds 0, 1), exact McNemar p = 0.0078" in line


def test_a_models_own_override_is_a_row_of_its_own(tmp_path):
    write_run(tmp_path / "a", "attention_coord_32x24", 0, [True], override="lr_1e-3")
    write_run(tmp_path / "b", "attention_coord_32x24", 1, [True], override="select_on_rollouts")
    models = sorted(r.model for r in load_records([tmp_path])[0])
    assert models == ["attention_coord_32x24", "attention_coord_32x24+lr_1e-3"]


def test_bad_report_input_is_one_error_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no results at" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "no evaluation results below" in capsys.readouterr().err
    write_run(tmp_path / "r", "full_128x96", 0, [True])
    out = ["--out", str(tmp_path / "o")]
    assert main(["report", str(tmp_path / "r"), "--table", "9.9", *out]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert (
        len(error) == 1
        and "unknown table '9.9'; choose from 5.1, 5.2, 6.1, 6.2, 7.1, 8.1, 9.1" in error[0]
        and error[0].endswith("9.5, 9.6")
    )
    assert not (tmp_path / "o").exists()
    assert main(["report", str(tmp_path / "r"), "--table", "6.3", *out]) == 0  # table 6.2's
    assert (tmp_path / "o" / "table_6_2.md").is_file()


@pytest.mark.parametrize(
    ("broken", "text"),
    [
        ("result.json", "{not json"),
        ("result.json", json.dumps({"episodes": [{"success": True}], "test_seed": None})),
        ("config.yaml", "trainer: [unclosed"),
    ],
)
def test_a_broken_result_or_config_is_one_error_line_naming_it(tmp_path, capsys, broken, text):
    path = write_run(tmp_path / "r", "full_128x96", 0, [True], with_training=False)
    (path.parent / broken).write_text(text)
    assert main(["report", str(tmp_path / "r"), "--out", str(tmp_path / "o")]) == 2
    (error,) = capsys.readouterr().err.strip().splitlines()
    assert error.startswith("error: ") and str(path) in error
    assert not (tmp_path / "o").exists()


def test_a_stored_record_of_the_wrong_types_is_refused_naming_its_line(tmp_path, capsys):
    write_report([write_run(tmp_path / "r", "full_128x96", 0, [True])], tmp_path / "o", ["9.1"])
    store = tmp_path / "o" / "records.jsonl"
    store.write_text(store.read_text().replace('"seed": 0', '"seed": "0"'))
    assert main(["report", str(store), "--out", str(tmp_path / "o2")]) == 2
    (error,) = capsys.readouterr().err.strip().splitlines()
    assert f"{store}:1 is not a record written by report (seed '0' is not an integer)" in error


@pytest.mark.slow
def test_a_fit_writes_a_result_the_report_reads(tiny_dataset, tmp_path):
    from tests.tiny import ROOT, tiny_config

    args = tiny_config(ROOT / "configs/attention_coord_32x24.yaml", tiny_dataset, tmp_path)
    assert main(["fit", *args, "--trainer.max_epochs", "1", "--seed_everything", "4"]) == 0
    (result,) = (tmp_path / "runs").glob("*/*/result.json")
    written = json.loads(result.read_text())
    assert written["training"]["generator"]["scene"] == "scene1"
    assert written["training"]["kept_on"] == "val/loss"  # the figure that chose the checkpoint
    assert written["tested_on"] == {"generator": written["training"]["generator"],
                                    "episode_steps": written["steps"]}  # fmt: skip
    assert written["parameters"] > 100_000 and 0 < written["inference_ms"] < 1000
    assert 0 < written["training_seconds"] < 600  # the fit clock of the kept checkpoint
    (record,), _ = load_records([tmp_path / "runs"])
    assert (record.model, record.seed, record.train_fraction) == ("attention_coord_32x24", 4, 0.8)


def test_a_dagger_run_is_a_table_of_its_own(tmp_path):
    run = tmp_path / "dagger_s2"
    run.mkdir()
    definition = {"configs": ["configs/attention_coord_32x24.yaml", "configs/overrides/x.yaml"],
                  "fit_args": ["--data.root", "data/d", "--seed_everything", "2"]}  # fmt: skip
    (run / "rounds.json").write_text(json.dumps({"definition": definition, "rounds": []}))
    result = {"data": "data/d", "test_seed": None, "test_distractors": "dataset", "rounds": [],
              "episodes": [{"success": True}] * 3 + [{"success": False}],
              "training": {"train_fraction": 0.8, "generator": _generator(noise=0.4)}}  # fmt: skip
    (run / "result.json").write_text(json.dumps(result))
    (record,), _ = load_records([tmp_path])
    assert (record.model, record.seed, record.protocol) == ("attention_coord_32x24", 2, "dagger")
    write_report([tmp_path], tmp_path / "out", ["9.1"])
    text = (tmp_path / "out" / "table_9_1.md").read_text()
    dagger = text.split("## Table 9.1")[-1]
    assert dagger.startswith(": trained without distractors, tested without (DAgger from DART 0.4")
    assert "| Attention Coord 32x24 | 75.0 +/- 0.0 (n 1) 3/4" in dagger


@pytest.mark.parametrize(
    ("fit_args", "round_0_config", "seed"),
    [
        (["--seed_everything=3"], None, 3),  # the = form, before round 0 wrote its config
        ([], {"seed_everything": 0, "model": {"class_path": "x.Y", "init_args": {"a": 1}}}, 0),
    ],
)
def test_a_dagger_runs_seed_and_model_are_the_ones_its_fits_trained_with(
    tmp_path, fit_args, round_0_config, seed
):
    run = tmp_path / "dagger"
    (run / "rounds/round_0").mkdir(parents=True)
    definition = {"configs": ["configs/full_128x96.yaml"], "fit_args": fit_args}
    (run / "rounds.json").write_text(json.dumps({"definition": definition, "rounds": []}))
    if round_0_config:
        (run / "rounds/round_0/config.yaml").write_text(yaml.safe_dump(round_0_config))
    result = {"data": "data/d", "test_seed": None, "rounds": [], "episodes": [{"success": True}],
              "training": {"train_fraction": 0.8, "generator": _generator()}}  # fmt: skip
    (run / "result.json").write_text(json.dumps(result))
    (record,), _ = load_records([tmp_path])
    assert record.seed == seed
    if round_0_config:
        assert (record.model_class, record.hyperparameters) == ("x.Y", {"a": 1})


def test_a_dagger_round_0_evaluation_is_a_fit_on_the_base_dataset(tmp_path):
    """``evaluate --out DIR/rounds/round_0/result.json``: round 0 trained as ``fit`` does, so
    it fills the behavioural-cloning table; a later round's evaluation is no protocol's."""
    run = tmp_path / "dagger_s1"
    definition = {"configs": ["configs/attention_coord_64x48.yaml"],
                  "fit_args": ["--data.root", "data/d", "--seed_everything", "1"]}  # fmt: skip
    for round_ in (0, 1):
        folder = run / "rounds" / f"round_{round_}"
        folder.mkdir(parents=True)
        (folder / "config.yaml").write_text(yaml.safe_dump({"seed_everything": 1}))
        result = {"data": "data/d", "test_seed": None, "test_distractors": "dataset",
                  "episodes": [{"success": True}, {"success": False}],
                  "training": {"train_fraction": 0.8, "generator": _generator()}}  # fmt: skip
        (folder / "result.json").write_text(json.dumps(result))
    (run / "rounds.json").write_text(json.dumps({"definition": definition, "rounds": []}))
    (record,), skipped = load_records([tmp_path])
    assert (record.model, record.seed, record.protocol) == ("attention_coord_64x48", 1, "bc")
    assert record.path.parent.name == "round_0" and [p.parent.name for p in skipped] == ["round_1"]
    override = yaml.safe_load(Path("configs/overrides/select_on_rollouts.yaml").read_text())
    (run / "rounds/round_0/config.yaml").write_text(yaml.safe_dump(override))
    (record,), _ = load_records([tmp_path])  # the rounds kept their checkpoints on rollouts
    assert record.model == "attention_coord_64x48_rollout_select"


def test_figures_are_drawn_for_the_filled_columns_and_linked(tmp_path):
    write_run(tmp_path / "r/a", "full_128x96", 0, [True, False])
    written = write_report([tmp_path / "r"], tmp_path / "out", ["5.1", "9.2"])
    names = {path.name for path in written}
    assert {"table_5_1_0_thresholds.png", "table_5_1_0_data.png"} <= names
    assert not any(name.startswith("table_9_2_") for name in names)  # nothing ran: no figure
    text = (tmp_path / "out" / "table_5_1.md").read_text()
    assert "(table_5_1_0_data.png)" in text
    assert (tmp_path / "out" / "table_5_1_0_data.png").read_bytes()[:4] == b"\x89PNG"


def test_table_9_6_reports_the_measured_costs_beside_the_thesis(tmp_path):
    for seed, minutes in ((0, 2.0), (1, 4.0)):
        path = write_run(tmp_path / f"r{seed}", "attention_coord_32x24", seed, [True])
        result = json.loads(path.read_text())
        result.update(parameters=128_000, inference_ms=1.5, training_seconds=60 * minutes)
        path.write_text(json.dumps(result))
    write_report([tmp_path], tmp_path / "out", ["9.6"])  # the costs alone, as --table 9.6
    assert not (tmp_path / "out" / "table_9_1.md").exists()
    assert "(table_9_6.md)" in (tmp_path / "out" / "index.md").read_text()
    text = (tmp_path / "out" / "table_9_6.md").read_text()
    assert "| Attention Coord 32x24 | 2 | 3.0 | 1.50 | 128,000 | 2 | 4 | 128K |" in text
    assert "| Full image 128x96 | 0 | - | - | - | 7 | 6 | 266K |" in text  # not run here
