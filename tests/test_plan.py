"""The reproduction plan: its cells, which of them the records hold, the dry run and a run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from lit_attention.__main__ import main
from lit_attention.report.records import Record
from lit_attention.report.table_spec import ROLLOUT_SELECTED
from lit_attention.report.thesis_tables import TABLES
from lit_attention.runs.plan import PlanError, load_plan, missing_settings, select
from lit_attention.runs.plan_run import pending_cells, run_plan

ROOT = Path(__file__).resolve().parents[1]
THESIS_PLAN = ROOT / "configs" / "plans" / "thesis.yaml"


def test_the_thesis_plan_holds_every_table():
    cells = load_plan(THESIS_PLAN)
    tables = {table for cell in cells for table in cell.tables}
    assert set(TABLES) <= tables  # 5.1 ... 9.5
    assert {"drift", "placement", "disc"} <= tables
    assert all(cell.config.is_file() for cell in cells)
    names = [cell.name for cell in cells]
    assert len(names) == len(set(names))  # one run folder a cell
    groups = {cell.group: cell for cell in cells}
    for cell in cells:  # a frozen part is trained on the cell's own data (a DART DSAE: DART)
        assert all(groups[group].data == cell.data for group in cell.needs.values()), cell.name


def _plan(tmp_path: Path, groups: list[dict], datasets: dict | None = None) -> Path:
    """A plan in tmp beside a copy of the configs it names (``configs/plans/p.yaml``)."""
    configs = tmp_path / "configs"
    (configs / "plans").mkdir(parents=True)
    for name in ("attention_coord_32x24", "full_128x96", "dsae"):
        shutil.copy(ROOT / "configs" / f"{name}.yaml", configs)
    (configs / "overrides").mkdir()
    shutil.copy(ROOT / "configs/overrides/select_on_rollouts.yaml", configs / "overrides")
    plan = configs / "plans" / "p.yaml"
    datasets = datasets or {"s1": {"scene": "scene1", "distractors": "scene"}}
    plan.write_text(yaml.safe_dump({"datasets": datasets, "groups": groups}))
    return plan


def _record(model: str, seed: int, test: str = "scene", **changes) -> Record:
    fields = dict(
        path=Path(f"r/{model}/{seed}/result.json"), model=model, seed=seed, scene="scene1",
        train_distractors="scene", test_distractors=test, train_fraction=0.8, expert_noise=0.0,
        target_placement="fixed", protocol="bc", trajectories="t", outcomes=(True, False),
    )  # fmt: skip
    return Record(**{**fields, **changes})


def test_a_cell_is_held_where_a_record_matches_its_training_and_each_test(tmp_path):
    groups = [
        {"name": "g", "tables": ["9.1"], "data": "s1", "seeds": [0, 1],
         "configs": ["attention_coord_32x24"], "test": ["dataset", "random"]},
        {"name": "low", "tables": ["5.1"], "data": "s1", "seeds": [0],
         "configs": ["attention_coord_32x24"], "train_fraction": 0.4},
        {"name": "sel", "tables": ["drift"], "data": "s1", "seeds": [0],
         "configs": ["full_128x96"], "overrides": ["overrides/select_on_rollouts"]},
    ]  # fmt: skip
    cells = load_plan(_plan(tmp_path, groups))
    seed0, seed1, low, selected = cells
    records = [
        _record("attention_coord_32x24", 0), _record("attention_coord_32x24", 0, "random"),
        _record("attention_coord_32x24", 1),
        _record("attention_coord_32x24", 1, "random", expert_noise=0.4),  # a DART run
        _record("attention_coord_32x24", 0, train_fraction=0.4, outcomes=()),  # no test
        _record("full_128x96", 0),  # kept on val/loss: not the closed-loop row
    ]  # fmt: skip
    assert missing_settings(seed0, records) == []
    assert missing_settings(seed1, records) == ["random"]
    assert missing_settings(low, records) == ["dataset"]
    assert selected.model == "full_128x96" + ROLLOUT_SELECTED
    assert missing_settings(selected, records) == ["dataset"]
    assert missing_settings(selected, [_record("full_128x96" + ROLLOUT_SELECTED, 0)]) == []
    assert [c.name for c in select(cells, ["5.1"])] == ["low/attention_coord_32x24 seed 0"]
    with pytest.raises(PlanError, match="--only '9.9' is no table of the plan"):
        select(cells, ["9.9"])


def test_a_cell_needing_a_checkpoint_brings_its_provider_when_its_folder_is_gone(tmp_path):
    groups = [
        {"name": "first", "tables": ["6.1"], "data": "s1", "seeds": [0],
         "configs": ["full_128x96"]},
        {"name": "second", "tables": ["9.1"], "data": "s1", "seeds": [0, 1],
         "configs": ["attention_coord_32x24"], "needs": {"model.x": "first"}},
    ]  # fmt: skip
    cells = load_plan(_plan(tmp_path, groups))
    records = [_record("full_128x96", 0), _record("attention_coord_32x24", 0)]
    pending = pending_cells(select(cells, ["9.1"]), records, tmp_path / "out")
    assert [(c.name, s) for c, s in pending] == [
        ("first/full_128x96 seed 0", ["dataset"]),  # held, but its checkpoint is not here
        ("second/attention_coord_32x24 seed 1", ["dataset"]),
    ]


@pytest.mark.parametrize(
    "group, message",
    [
        ({"name": "g", "data": "nope", "configs": []}, "uses dataset 'nope'"),
        ({"name": "g", "data": "s1", "configs": ["missing"]}, "no config"),
        ({"name": "g", "data": "s1", "configs": [], "colour": 1}, "unknown key 'colour'"),
        ({"name": "g", "data": "s1", "configs": [], "test": ["sideways"]},
         "unknown test setting 'sideways'"),
        ({"name": "g", "data": "s1", "configs": [], "kind": "dagger"}, "a dagger group"),
        ({"name": "g", "data": "s1", "configs": [], "needs": {"model.x": "h"}}, None),
    ],
)  # fmt: skip
def test_a_bad_plan_is_refused_naming_the_entry(tmp_path, group, message):
    plan = _plan(tmp_path, [group])
    if message is None:  # a need no group provides: refused once every group is read
        group = {**group, "configs": ["full_128x96"]}
        plan = _plan(tmp_path / "other", [group])
        message = "needs model.x from group 'h'"
    with pytest.raises(PlanError, match=message):
        load_plan(plan)


def test_the_command_refuses_mixed_or_missing_plans(tmp_path, capsys):
    assert main(["reproduce", "--plan", str(tmp_path / "none.yaml"), "--dry-run"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["reproduce", "--jobs", "2", "--config", str(ROOT / "configs/base.yaml")]) == 2
    assert "--jobs selects cells of a plan" in capsys.readouterr().err
    assert main(["reproduce", "--plan", str(THESIS_PLAN), "--config", "x.yaml"]) == 2
    assert "one of them" in capsys.readouterr().err


def test_the_dry_run_lists_each_missing_cell_with_its_cost(tmp_path, capsys):
    groups = [{"name": "g", "tables": ["9.1"], "data": "s1", "seeds": [0, 1],
               "configs": ["attention_coord_32x24"]}]  # fmt: skip
    plan = _plan(tmp_path, groups)
    store = tmp_path / "docs" / "records.jsonl"
    store.parent.mkdir()
    from lit_attention.report.record_store import write_store

    timed = _record("attention_coord_32x24", 0, training_seconds=600.0)
    write_store(store, [timed])
    args = ["reproduce", "--plan", str(plan), "--dry-run", "--records", str(store),
            "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(args) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0] == "table 9.1: 1 missing cells, 0.3 core-hours"
    assert printed[1] == "  g/attention_coord_32x24 seed 1 [dataset]: 17 min (table 9.6)"
    assert printed[-1] == "1 of 2 cells missing: 0.3 core-hours in all (one core a cell)"
    assert not (tmp_path / "out").exists() and not (tmp_path / "docs" / "results").exists()


@pytest.mark.slow
def test_a_plan_runs_its_missing_cells_once_and_renders_their_records(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # data/NAME, as a plan is run from the checkout
    tiny = {"scene": "scene1", "distractors": "scene", "demos": 8, "test_trajectories": 2,
            "image_width": 64, "image_height": 48}  # fmt: skip
    cheap = tmp_path / "cheap.yaml"  # two validation episodes, no bars
    base = yaml.safe_load((ROOT / "configs/base.yaml").read_text())
    for callback in base["trainer"]["callbacks"]:
        if callback["class_path"].endswith("RolloutEvaluation"):
            callback["init_args"].update(episodes=2, workers=1)
    cheap.write_text(yaml.safe_dump({"trainer": {"callbacks": base["trainer"]["callbacks"],
                                                 "enable_progress_bar": False}}))  # fmt: skip
    groups = [{"name": "g", "tables": ["9.1"], "data": "tiny", "seeds": [0],
               "configs": ["attention_coord_32x24"], "test": ["dataset", "random"],
               "fit_args": ["--config", str(cheap), "--trainer.max_epochs", "1"]}]  # fmt: skip
    plan = _plan(tmp_path, groups, {"tiny": tiny})
    store, docs, out = tmp_path / "records.jsonl", tmp_path / "results", tmp_path / "out"
    lines: list[str] = []
    ran = run_plan(plan, out, records_file=store, docs=docs, readme=None, log=lines.append)
    assert ran == ["g/attention_coord_32x24 seed 0"]
    folder = out / "g" / "attention_coord_32x24" / "seed0"
    assert (folder / "result_random.json").is_file() and (folder / "plan_cost.json").is_file()
    stored = [json.loads(line) for line in store.read_text().splitlines()]
    assert sorted(r["test_distractors"] for r in stored) == ["random", "scene"]
    assert all(r["device"] and r["precision"] for r in stored)  # where it was trained, how
    assert (docs / "table_9_1.md").is_file() and (docs / "index.md").is_file()
    shutil.rmtree(out)  # the records alone now hold the cell: nothing is trained again
    assert run_plan(plan, out, records_file=store, docs=docs, readme=None, log=print) == []
    assert not out.exists()


def test_the_plans_dagger_starts_from_the_dart_level_validation_chose():
    from lit_attention.report.dart_choice import dart_choices
    from lit_attention.report.record_store import read_store

    choices = dart_choices(read_store(ROOT / "docs" / "records.jsonl"))
    for cell in load_plan(THESIS_PLAN):
        scene = "disc_insertion" if cell.is_disc else cell.data.get("scene")
        chosen = choices.get((scene, cell.model))
        if cell.kind == "dagger" and chosen is not None:
            assert cell.data.get("expert_noise") == chosen, cell.name


def test_the_dart_choice_reads_the_validation_episodes_only():
    from lit_attention.report.dart_choice import dart_choices, render_dart_choice
    from lit_attention.report.tested import ON_VALIDATION

    def run(level: float, wins: int, test: str = "scene" + ON_VALIDATION) -> Record:
        outcomes = (True,) * wins + (False,) * (10 - wins)
        return _record("c", 0, test, expert_noise=level, outcomes=outcomes)

    records = [run(0.2, 5), run(0.4, 7), run(0.6, 7), run(0.2, 10, "scene")]  # a test: unread
    assert dart_choices(records) == {("scene1", "c"): 0.4}  # the tie goes to the lower noise
    assert "| scene1 | c | 50.0 (5/10 [24, 76]) | 70.0 (7/10" in render_dart_choice(records)
    assert dart_choices(records[:2]) == {}  # not every level validated: no choice


def test_only_runs_the_named_tables_in_their_order(tmp_path):
    groups = [
        {"name": "a", "tables": ["5.1"], "data": "s1", "seeds": [0], "configs": ["full_128x96"]},
        {"name": "b", "tables": ["9.5"], "data": "s1", "seeds": [0],
         "configs": ["attention_coord_32x24"], "needs": {"model.x": "c"}},
        {"name": "c", "tables": ["6.1"], "data": "s1", "seeds": [0], "configs": ["full_128x96"]},
    ]  # fmt: skip
    cells = load_plan(_plan(tmp_path, groups))
    assert [c.group for c in select(cells, ["9.5", "5.1"])] == ["c", "b", "a"]
    assert [c.group for c in select(cells, ["5.1", "9.5"])] == ["a", "c", "b"]


def test_workers_sharing_a_plan_run_each_missing_cell_once(tmp_path, monkeypatch):
    import lit_attention.runs.plan_run as plan_run

    groups = [{"name": "g", "tables": ["9.1"], "data": "s1", "seeds": [0, 1, 2],
               "configs": ["attention_coord_32x24"]}]  # fmt: skip
    cells = load_plan(_plan(tmp_path, groups))
    ran: list[str] = []
    monkeypatch.setattr(plan_run, "run_cell", lambda cell, *_: ran.append(cell.name) or 0.5)
    storage = f"sqlite:///{tmp_path}/plan.db"
    pending = [(cells[0], ["dataset"]), (cells[2], ["dataset"])]  # seed 1: held
    plan_run._grid_study(plan_run._definition(cells, tmp_path), storage, 60)  # as the parent
    plan_run._work(cells, pending, tmp_path, storage, log=lambda _: None)
    plan_run._work(cells, pending, tmp_path, storage, log=lambda _: None)  # a second worker
    assert ran == ["g/attention_coord_32x24 seed 0", "g/attention_coord_32x24 seed 2"]


def test_a_plan_trains_a_dsae_cell_and_keeps_its_validation_figures(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tiny = {"scene": "scene1", "distractors": "scene", "demos": 8, "test_trajectories": 2,
            "image_width": 64, "image_height": 48}  # fmt: skip
    quick = ["--trainer.max_epochs", "1", "--trainer.enable_progress_bar", "false"]
    groups = [{"name": "d", "tables": ["6.1"], "data": "tiny", "seeds": [0], "configs": ["dsae"],
               "test": ["figures"], "fit_args": quick}]  # fmt: skip
    plan = _plan(tmp_path, groups, {"tiny": tiny})
    store, docs, out = tmp_path / "records.jsonl", tmp_path / "results", tmp_path / "out"
    lines: list[str] = []
    ran = run_plan(plan, out, records_file=store, docs=docs, readme=None, log=lines.append)
    assert ran == ["d/dsae seed 0"]
    result = json.loads((out / "d" / "dsae" / "seed0" / "result.json").read_text())
    assert "val/loss" in result["figures"] and "success_rate" not in result
    assert any("best checkpoint" in line and "val/loss" in line for line in lines), lines
    assert run_plan(plan, out, records_file=store, docs=docs, readme=None, log=print) == []
