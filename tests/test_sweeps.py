"""Optuna sweeps: window sizes and keypoints, shared storage, resume after a kill, bad input."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from lit_attention.cli import main
from lit_attention.runs.study import JOURNAL, window_size
from tests.tiny import ROOT

COORD = ROOT / "configs/attention_coord_32x24.yaml"


def tiny_fit_args(dataset: Path, tmp_path: Path, epochs: int = 1) -> list[str]:
    override = tmp_path / "sweep_tiny.yaml"
    override.write_text(
        f"data:\n  init_args:\n    root: {dataset}\n"
        f"trainer:\n  max_epochs: {epochs}\n  default_root_dir: {tmp_path}\n"
    )
    return ["--config", str(override)]


def journal_study(out: Path, name: str) -> optuna.Study:
    backend = optuna.storages.journal.JournalFileBackend(str(out / JOURNAL))
    return optuna.load_study(study_name=name, storage=optuna.storages.JournalStorage(backend))


def test_window_offsets_map_to_the_thesis_range():
    assert window_size(0.0, 0.0) == (24, 24)
    assert window_size(1.0, 1.0) == (128, 96)
    assert window_size(0.5, 0.5) == (76, 60)


def test_two_workers_share_one_study_without_losing_or_repeating_trials(tiny_dataset, tmp_path):
    out = tmp_path / "sweep"
    fit = tiny_fit_args(tiny_dataset, tmp_path)
    args = ["sweep", "window-size", "--config", str(COORD), "--out", str(out), "--trials", "3",
            "--workers", "2", "--no-evaluate", "--", *fit]  # fmt: skip
    assert main(args) == 0
    study = journal_study(out, "window-size-attention_coord_32x24")
    complete = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert sorted(t.number for t in complete) == [0, 1, 2]
    assert len({tuple(t.params.values()) for t in complete}) == 3  # each worker samples its own
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["best_value"] == min(t.value for t in complete)
    assert (out / "results.md").is_file() and (out / "optimization_history.png").is_file()
    for trial in complete:
        assert Path(trial.user_attrs["checkpoint"]).is_file()


@pytest.mark.slow
def test_a_killed_sweep_resumes_and_completes(tiny_dataset, tmp_path):
    out = tmp_path / "sweep"
    command = [str(Path(sys.executable).with_name("lit-attention")), "sweep", "window-size",
               "--config", str(COORD), "--out", str(out), "--trials", "3", "--no-evaluate",
               "--", *tiny_fit_args(tiny_dataset, tmp_path, epochs=4)]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    name = "window-size-attention_coord_32x24"
    deadline = time.monotonic() + 240
    running = []
    while time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.3)
        if (out / JOURNAL).is_file():
            trials = journal_study(out, name).get_trials()
            running = [t for t in trials if t.number >= 1 and t.state.name == "RUNNING"]
            if running:
                break
    assert running, "the sweep never reached its second trial"
    process.send_signal(signal.SIGKILL)
    process.wait()
    resumed = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    states = {t.number: t.state.name for t in journal_study(out, name).get_trials()}
    assert states[running[0].number] == "FAIL"  # the killed trial, run again as a new one
    assert list(states.values()).count("COMPLETE") == 3


def test_a_feature_index_sweep_tries_each_keypoint_once_across_workers(
    tiny_dataset, tiny_dsae, tmp_path
):
    out = tmp_path / "features"
    fit = [*tiny_fit_args(tiny_dataset, tmp_path), "--model.dsae_checkpoint", str(tiny_dsae)]
    config = ROOT / "configs/heuristic_32x24.yaml"
    args = ["sweep", "feature-index", "--config", str(config), "--out", str(out), "--keypoints",
            "4", "--trials", "3", "--workers", "2", "--no-evaluate", "--", *fit]  # fmt: skip
    assert main(args) == 0
    summary = json.loads((out / "sweep.json").read_text())
    indices = [row["params"]["feature_index"] for row in summary["trials"]]
    # two workers drawing from Optuna's grid sampler at once could both take one keypoint
    assert len(indices) == len(set(indices)) == 3 and all(0 <= i < 4 for i in indices)


def test_bad_sweep_input_is_one_line(tiny_dataset, tmp_path, capsys):
    fit = tiny_fit_args(tiny_dataset, tmp_path)
    base = ["sweep", "window-size", "--config", str(COORD), "--no-evaluate"]
    assert main([*base, "--out", str(tmp_path / "a"), "--trials", "1", "--", *fit]) == 0
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "a"), "--trials", "2", "--", *fit]) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "a study named 'window-size-attention_coord_32x24' already exists with other" in error
    unreachable = f"sqlite:///{tmp_path}/missing/dir/study.db"
    assert main([*base, "--out", str(tmp_path / "b"), "--storage", unreachable, "--", *fit]) == 2
    assert "cannot reach the study storage" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()  # nothing written for a study never opened
    keypoints = [*base, "--out", str(tmp_path / "k"), "--keypoints", "0", "--", *fit]
    assert main(keypoints) == 2
    assert "error: --keypoints must be at least 1, got 0" in capsys.readouterr().err
    assert main(["sweep", "size", "--config", str(COORD), "--out", str(tmp_path / "c")]) == 2
    assert (
        "unknown sweep 'size'; choose one of window-size, feature-index" in capsys.readouterr().err
    )


@pytest.mark.slow
def test_workers_share_a_study_on_a_postgresql_server(tiny_dataset, tmp_path, postgres_url):
    out = tmp_path / "sweep"
    fit = tiny_fit_args(tiny_dataset, tmp_path)
    args = ["sweep", "window-size", "--config", str(COORD), "--out", str(out), "--trials", "3",
            "--workers", "2", "--storage", postgres_url, "--no-evaluate", "--", *fit]  # fmt: skip
    assert main(args) == 0
    study = optuna.load_study(study_name="window-size-attention_coord_32x24", storage=postgres_url)
    complete = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert sorted(t.number for t in complete) == [0, 1, 2]
    assert json.loads((out / "sweep.json").read_text())["best_value"] == study.best_value
    assert not (out / JOURNAL).exists()  # the server holds the study


def test_diverged_trials_fail_and_the_sweep_goes_on_until_all_diverge(
    tiny_dataset, tmp_path, capsys
):
    out = tmp_path / "sweep"
    fit = [*tiny_fit_args(tiny_dataset, tmp_path), "--model.lr", "1e30"]  # every step blows up
    args = ["sweep", "window-size", "--config", str(COORD), "--out", str(out), "--trials", "2",
            "--no-evaluate", "--", *fit]  # fmt: skip
    assert main(args) == 2
    output = capsys.readouterr()
    assert "trial 0: failed" in output.out and "trial 1: failed" in output.out
    assert "error: 2 trials diverged" in output.err
    states = [t.state.name for t in journal_study(out, "window-size-attention_coord_32x24").trials]
    assert states == ["FAIL", "FAIL"]


def test_a_window_trained_before_is_not_trained_again(tiny_dataset, tmp_path):
    from lit_attention.runs.sweeps import run_sweep

    out = tmp_path / "sweep"
    same = {"width_offset": 0.1, "height_offset": 0.2}  # 34x38 both times
    other = {"width_offset": 0.9, "height_offset": 0.9}
    summary = run_sweep("window-size", COORD, out, trials=3, evaluate=False,
                        fit_args=tiny_fit_args(tiny_dataset, tmp_path),
                        enqueue=[same, other, same])  # fmt: skip
    rows = {row["number"]: row for row in summary["trials"]}
    assert rows[2]["window"] == rows[0]["window"] == [34, 38]
    assert rows[2]["value"] == rows[0]["value"] and rows[2]["seconds"] is None  # not trained
    trial = journal_study(out, "window-size-attention_coord_32x24").trials[2]
    assert trial.user_attrs["repeat_of"] == 0
    assert sorted(p.name for p in (out / "trials").iterdir()) == ["trial_0", "trial_1"]


def test_a_trial_whose_worker_on_another_machine_went_silent_is_failed_and_trained_again(
    tiny_dataset, tmp_path
):
    """RDB sweeps keep Optuna's heartbeat: each trial beats while it trains, and a running
    trial that stopped beating (its worker elsewhere gone) is failed and queued again."""
    import sqlalchemy

    from lit_attention.runs.study import Space, open_study

    url = f"sqlite:///{tmp_path}/study.db"
    out, fit = tmp_path / "sweep", tiny_fit_args(tiny_dataset, tmp_path)
    name = "window-size-attention_coord_32x24"
    definition = {"sweep": "window-size", "config": str(COORD), "fit_args": fit, "trials": 2,
                  "keypoints": 64}  # fmt: skip
    study = open_study(Space("window-size", 64), out, url, name, definition, 0)
    silent = study.ask({"width_offset": optuna.distributions.FloatDistribution(0, 1)})
    silent.set_user_attr("host", "another-machine")  # not this machine's pid to check
    study._storage.record_heartbeat(silent._trial_id)
    engine = sqlalchemy.create_engine(url)
    with engine.begin() as connection:  # its last beat an hour ago
        connection.execute(sqlalchemy.text(
            "UPDATE trial_heartbeats SET heartbeat = datetime(heartbeat, '-1 hour')"
        ))  # fmt: skip
    args = ["sweep", "window-size", "--config", str(COORD), "--out", str(out), "--trials", "2",
            "--storage", url, "--no-evaluate", "--", *fit]  # fmt: skip
    assert main(args) == 0
    trials = optuna.load_study(study_name=name, storage=url).trials
    assert [t.state.name for t in trials] == ["FAIL", "COMPLETE", "COMPLETE"]
    assert trials[1].system_attrs["failed_trial"] == silent.number  # the retry of the silent one
    with engine.connect() as connection:  # every trial trained here beat while it trained
        beaten = connection.execute(sqlalchemy.text("SELECT trial_id FROM trial_heartbeats"))
        assert {row[0] for row in beaten} == {t._trial_id for t in trials}


def test_a_sweep_that_trained_nothing_is_redefined_and_a_folder_holds_one_sweep(
    tiny_dataset, tmp_path, capsys
):
    out, fit = tmp_path / "sweep", tiny_fit_args(tiny_dataset, tmp_path)
    base = ["sweep", "window-size", "--out", str(out), "--trials", "1", "--no-evaluate"]
    coord = [*base, "--config", str(COORD)]
    assert main([*coord, "--", *fit, "--trainer.max_epochs", "many"]) == 2  # its trial fails
    capsys.readouterr()
    assert main([*coord, "--", *fit]) == 0  # the corrected command, in the same folder
    study = journal_study(out, "window-size-attention_coord_32x24")
    assert [t.state.name for t in study.trials] == ["FAIL", "COMPLETE"]
    other = [*base, "--config", str(ROOT / "configs/attention_coord_64x48.yaml"), "--", *fit]
    before = (out / "sweep.json").read_bytes()
    assert main(other) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"error: {out} holds the sweep 'window-size-attention_coord_32x24', not "
        "'window-size-attention_coord_64x48'; pass another --out"
    )
    assert (out / "sweep.json").read_bytes() == before


def test_a_dead_workers_trial_fails_even_where_its_pid_was_taken_again():
    from lit_attention.runs.study import _start_time, fail_dead_trials

    study = optuna.create_study()
    parent = os.getppid()  # alive: the pid of a worker, or of a later process that took it
    for started in (_start_time(parent), "1"):
        trial = study.ask()
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("pid", parent)
        trial.set_user_attr("started", started)
    assert fail_dead_trials(study) == 1
    states = [t.state for t in study.get_trials()]
    assert states == [TrialState.RUNNING, TrialState.FAIL]
