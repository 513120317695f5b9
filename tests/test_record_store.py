"""A report's ``records.jsonl``: its tables rendered again once the run folders are gone."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from lit_attention.cli import main
from lit_attention.report.record_store import RECORDS_FILE, read_store
from lit_attention.report.tables import write_report
from tests.test_tables import write_run

TABLE = "table_9_1.md"


def _coord_cell(table: str) -> str:
    row = next(line for line in table.splitlines() if line.startswith("| Attention Coord 32x24 |"))
    return row.split("|")[2].strip()  # Scene 1


def test_the_stored_records_render_the_same_tables_without_their_runs(tmp_path):
    for seed, wins in enumerate([[True] * 8 + [False] * 2, [True] * 6 + [False] * 4]):
        write_run(tmp_path / "r" / f"coord/seed{seed}", "attention_coord_32x24", seed, wins)
    write_run(tmp_path / "r/full", "full_128x96", 0, [True] * 3 + [False] * 7)
    write_report([tmp_path / "r"], tmp_path / "first", ["9.1"], log=print)
    shutil.rmtree(tmp_path / "r")
    store = tmp_path / "first" / RECORDS_FILE
    assert len(read_store(store)) == 3
    write_report([store], tmp_path / "again", ["9.1"], log=print)
    for name in (TABLE, "headline.md", "index.md", RECORDS_FILE):
        assert (tmp_path / "again" / name).read_text() == (tmp_path / "first" / name).read_text()
    assert _coord_cell((tmp_path / "again" / TABLE).read_text()).startswith("70.0 +/- 10.0 (n 2)")


def test_a_fresh_result_fills_its_seeds_cell_and_the_same_one_is_kept_once(tmp_path):
    write_run(tmp_path / "old/seed0", "attention_coord_32x24", 0, [True] * 8 + [False] * 2)
    write_report([tmp_path / "old"], tmp_path / "first", ["9.1"], log=print)
    store = tmp_path / "first" / RECORDS_FILE
    shutil.copytree(tmp_path / "old", tmp_path / "copy")  # the same evaluation elsewhere
    write_report([store, tmp_path / "copy"], tmp_path / "same", ["9.1"], log=print)
    assert len(read_store(tmp_path / "same" / RECORDS_FILE)) == 1
    write_run(tmp_path / "rerun/seed0", "attention_coord_32x24", 0, [True] * 5 + [False] * 5)
    write_report([store, tmp_path / "rerun"], tmp_path / "new", ["9.1"], log=print)
    assert _coord_cell((tmp_path / "new" / TABLE).read_text()).startswith("50.0 +/- 0.0 (n 1)")
    kept = read_store(tmp_path / "new" / RECORDS_FILE)
    assert [sum(r.outcomes) for r in kept] == [5, 8]  # the fresh one first, the old one kept
    write_report([tmp_path / "new" / RECORDS_FILE], tmp_path / "later", ["9.1"], log=print)
    assert _coord_cell((tmp_path / "later" / TABLE).read_text()).startswith("50.0 +/- 0.0 (n 1)")


def test_a_bad_records_file_is_one_error_line(tmp_path, capsys):
    out = ["--out", str(tmp_path / "o")]
    assert main(["report", str(tmp_path / "none.jsonl"), *out]) == 2
    assert "no records file at" in capsys.readouterr().err
    (tmp_path / "binary.jsonl").write_bytes(b"\xff\xfe")
    assert main(["report", str(tmp_path / "binary.jsonl"), *out]) == 2
    assert "binary.jsonl is not a records.jsonl written by report" in capsys.readouterr().err
    (tmp_path / "bad.jsonl").write_text('{"path": "x"}\n')
    assert main(["report", str(tmp_path / "bad.jsonl"), *out]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "bad.jsonl:1 is not a record written by report" in error[0]
    assert not (tmp_path / "o").exists()


def test_a_result_read_again_replaces_its_stored_record_in_every_table(tmp_path):
    path = write_run(tmp_path / "run/seed0", "attention_coord_32x24", 0, [True] * 2 + [False] * 8)
    result = json.loads(path.read_text())
    path.write_text(json.dumps(result | {"training_seconds": 600.0}))
    write_report([tmp_path / "run"], tmp_path / "first", ["9.1", "9.6"], log=print)
    store = tmp_path / "first" / RECORDS_FILE
    rerun = result | {"episodes": [{"success": w} for w in [True] * 3 + [False] * 7]}
    path.write_text(json.dumps(rerun | {"training_seconds": 1200.0}))  # rerun in the same folder
    write_report([store, tmp_path / "run"], tmp_path / "again", ["9.1", "9.6"], log=print)
    assert [sum(r.outcomes) for r in read_store(tmp_path / "again" / RECORDS_FILE)] == [3]
    assert _coord_cell((tmp_path / "again" / TABLE).read_text()).startswith("30.0 +/- 0.0 (n 1)")
    costs = (tmp_path / "again" / "table_9_6.md").read_text()
    assert "| Attention Coord 32x24 | 1 | 20.0 |" in costs


def test_a_result_no_table_holds_is_named_in_the_index(tmp_path):
    write_run(tmp_path / "r/a", "attention_coord_32x24", 0, [True])
    write_run(tmp_path / "r/b", "attention_coord_32x24", 0, [False])  # the same cell and seed
    write_run(tmp_path / "r/c", "my_new_model", 0, [True])
    write_report([tmp_path / "r"], tmp_path / "out", ["9.1"], log=print)
    index = (tmp_path / "out" / "index.md").read_text()
    assert "Read but in no table's cell" in index
    assert f"`{tmp_path / 'r/b/result.json'}` (attention_coord_32x24, seed 0)" in index
    assert f"`{tmp_path / 'r/c/result.json'}` (my_new_model, seed 0)" in index
    assert "r/a/result.json" not in index


def test_a_result_read_again_from_another_folder_still_replaces_its_record(tmp_path, monkeypatch):
    path = write_run(tmp_path / "exp/results/coord/seed0", "attention_coord_32x24", 0,
                     [True] * 6 + [False] * 4)  # fmt: skip
    monkeypatch.chdir(tmp_path)  # the first report names it from above the experiment
    write_report([Path("exp/results")], tmp_path / "first", ["9.1"], log=print)
    result = json.loads(path.read_text())
    rerun = result | {"episodes": [{"success": w} for w in [True] * 3 + [False] * 7]}
    path.write_text(json.dumps(rerun))
    monkeypatch.chdir(tmp_path / "exp")  # the next from inside it
    write_report([tmp_path / "first" / RECORDS_FILE, Path("results")], tmp_path / "again",
                 ["9.1"], log=print)  # fmt: skip
    assert [sum(r.outcomes) for r in read_store(tmp_path / "again" / RECORDS_FILE)] == [3]


def test_a_copied_result_is_one_evaluation_in_the_store():
    from dataclasses import replace

    from lit_attention.report.record_store import merge_records
    from tests.test_claims import _run

    run = _run("full_128x96", 50)
    copy = replace(run, path=run.path.with_name("result_none.json"))  # the grid's copy
    assert merge_records([run, copy], []) == [run]
    assert merge_records([run], [copy]) == [run]


def test_a_result_evaluate_wrote_elsewhere_is_read_through_its_checkpoints_run(tmp_path):
    run = tmp_path / "runs" / "attention_coord_32x24" / "version_0"
    write_run(run, "attention_coord_32x24", 3, [True, False, True])
    (run / "checkpoints").mkdir()
    checkpoint = run / "checkpoints" / "best-epoch=1.ckpt"
    import torch

    torch.save({"hyper_parameters": {}}, checkpoint)
    result = json.loads((run / "result.json").read_text())
    (run / "result.json").unlink()
    elsewhere = tmp_path / "evaluations" / "c32.json"
    elsewhere.parent.mkdir()
    elsewhere.write_text(json.dumps({**result, "checkpoint": str(checkpoint)}))
    from lit_attention.report.records import load_records

    (record,), skipped = load_records([elsewhere])
    assert skipped == [] and (record.model, record.seed) == ("attention_coord_32x24", 3)
