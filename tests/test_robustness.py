"""The robustness suite: checkpoints under perturbation factors, paired with the unperturbed
run episode by episode, with grounding; its table, heatmap and refusals."""

from __future__ import annotations

import json

import pytest

from lit_attention.cli import main
from lit_attention.report.robustness import heatmap_png, robustness_rows, robustness_table
from lit_attention.report.statistics import mcnemar_p
from lit_attention.runs.robustness import run_robustness
from tests.tiny import ROOT, tiny_config

COORD = ROOT / "configs/attention_coord_32x24.yaml"


@pytest.fixture(scope="module")
def crop_ckpt(tiny_dataset, tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("run")
    args = ["fit", *tiny_config(COORD, tiny_dataset, tmp_path), "--trainer.max_epochs", "1"]
    assert main(args) == 0
    (ckpt,) = (tmp_path / "runs").rglob("best-*.ckpt")
    return ckpt


def test_the_suite_measures_each_cell_once_with_grounding(crop_ckpt, tmp_path, monkeypatch):
    out = tmp_path / "robust"
    lines: list[str] = []
    rows = run_robustness([crop_ckpt], out, factors=["light_direction", "occlusion"],
                          strengths=[1, 3], trajectories=2, workers=1, log=lines.append,
                          quiet=True)  # fmt: skip
    assert len(rows) == 1 + 2 * 2
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    base = json.loads((folder / "result_unperturbed.json").read_text())
    strong = json.loads((folder / "result_light_direction_s3.json").read_text())
    assert base["perturbation"]["factor"] == "unperturbed"  # never taken for the run's test
    assert strong["perturbation"]["strength"] == 3 and folder.name.endswith(crop_ckpt.stem)
    assert [e["success"] is not None for e in strong["episodes"]] == [True, True]
    assert base["grounding"]["kind"] == "window"  # the crop's window against the target mask
    assert all("on_target_share" in e["grounding"] for e in base["episodes"])
    table = (out / "robustness.md").read_text()
    assert "| light_direction | 3 |" in table and "| unperturbed | - |" in table
    assert (out / "robustness.png").read_bytes().startswith(b"\x89PNG")
    from lit_attention.report.records import find_results, read_record
    from lit_attention.report.tables import write_report

    records = [read_record(p) for p in find_results([out])]
    assert {r.perturbation for r in records} == {"unperturbed 0", "light_direction 1",
                                                 "light_direction 3", "occlusion 1",
                                                 "occlusion 3"}  # fmt: skip
    conditions = {r.test_distractors.split(", perturbed: ")[1] for r in records}
    assert conditions == {r.perturbation for r in records}  # each its own, in no thesis cell
    write_report([out], tmp_path / "report", log=lines.append)
    page = (tmp_path / "report" / "robustness.md").read_text()
    assert "| light_direction | 3 |" in page and (tmp_path / "report" / "robustness.png").is_file()
    import lit_attention.runs.robustness as robustness

    def refuse(*args, **kwargs):
        raise AssertionError("a measured cell ran again")

    monkeypatch.setattr(robustness, "evaluate_checkpoint", refuse)
    again = run_robustness([crop_ckpt], out, factors=["light_direction", "occlusion"],
                           strengths=[1, 3], trajectories=2, workers=1, log=lines.append,
                           quiet=True)  # fmt: skip
    assert again == rows and "0 to run" in lines[-2]
    with pytest.raises(ValueError, match="measured with 2 trajectories, seed 0 .* asks for 3"):
        run_robustness([crop_ckpt], out, factors=["occlusion"], strengths=[1], trajectories=3,
                       workers=1, log=lines.append, quiet=True)  # fmt: skip


def test_each_perturbed_cell_pairs_with_its_runs_unperturbed_one():
    def result(successes):
        return {"episodes": [{"success": s} for s in successes], "grounding": None}

    base, dark = [True] * 8 + [False] * 2, [True] * 2 + [False] * 8
    rows = robustness_rows([("run", "unperturbed", 0, result(base)),
                            ("run", "light_colour", 2, result(dark))])  # fmt: skip
    assert rows[1]["drop_points"] == 60.0 and rows[1]["p"] == mcnemar_p(base, dark)
    assert "| run | light_colour | 2 | 20.0 [" in robustness_table(rows)
    assert heatmap_png(rows).startswith(b"\x89PNG")


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--factors", "fog"], "fog"),
        (["--strengths", "4"], "4"),
        (["--trajectories", "0"], "--trajectories must be at least 1, got 0"),
    ],
)
def test_bad_suite_input_is_one_error_line(args, fragment, crop_ckpt, tmp_path, capsys):
    out = tmp_path / "robust"
    assert main(["robustness", "--ckpt", str(crop_ckpt), "--out", str(out), *args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], lines
    assert not out.exists()
