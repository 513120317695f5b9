"""A grid shared by workers through PostgreSQL: every cell once, a killed worker's cell resumed."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from lit_attention.cli import main
from tests.tiny import ROOT, tiny_override

COORD = ROOT / "configs/attention_coord_32x24.yaml"
NAME = "attention_coord_32x24+tiny"


def _grid_study(url: str) -> optuna.Study:
    (name,) = [n for n in optuna.get_all_study_names(url) if n.startswith("grid-")]
    return optuna.load_study(study_name=name, storage=url)


def _wait_for(condition, seconds: float = 180.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError("the shared grid did not get there in time")
        time.sleep(0.2)


def _checkpointed_cell(url: str, pid: int, out: Path) -> bool:
    """Whether worker ``pid`` runs a cell that has written its first ``last.ckpt``."""
    try:
        running = _grid_study(url).get_trials(states=(TrialState.RUNNING,))
    except ValueError:  # the study is not made yet
        return False
    for trial in running:
        if trial.user_attrs.get("pid") == pid:
            seed = trial.user_attrs["run"].split(" seed ")[1]
            return (out / NAME / f"seed{seed}.partial/checkpoints/last.ckpt").is_file()
    return False


@pytest.mark.slow
def test_two_workers_share_a_grid_and_one_killed_leaves_its_cell_to_the_other(
    tiny_dataset, tmp_path, postgres_url
):
    out = tmp_path / "results"
    grid = ["reproduce", "--config", str(COORD), "--override",
            str(tiny_override(tiny_dataset, tmp_path)), "--seeds", "0", "1", "2", "--out",
            str(out), "--storage", postgres_url, "--heartbeat", "1"]  # fmt: skip
    fit = ["--", "--trainer.max_epochs", "3"]
    worker = [sys.executable, "-m", "lit_attention", *grid, "--worker", *fit]
    logs = [open(tmp_path / f"worker{i}.log", "w") for i in (0, 1)]  # noqa: SIM115
    doomed = subprocess.Popen(worker, stdout=logs[0], stderr=subprocess.STDOUT, cwd=ROOT)
    _wait_for(lambda: _checkpointed_cell(postgres_url, doomed.pid, out))
    other = subprocess.Popen(worker, stdout=logs[1], stderr=subprocess.STDOUT, cwd=ROOT)
    doomed.kill()  # mid-cell: after its first epoch, before its result
    doomed.wait()
    assert other.wait(timeout=600) == 0, (tmp_path / "worker1.log").read_text()
    for log in logs:
        log.close()
    assert main([*grid, *fit]) == 0  # the launcher finds every cell done and tabulates

    study = _grid_study(postgres_url)
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    assert sorted(t.params["cell"] for t in complete) == [0, 1, 2]  # each cell once
    (killed,) = [t for t in study.get_trials(states=(TrialState.FAIL,))
                 if t.user_attrs.get("pid") == doomed.pid]  # fmt: skip
    retried = [t for t in complete if t.params["cell"] == killed.params["cell"]]
    assert retried[0].user_attrs["pid"] == other.pid
    seed = killed.user_attrs["run"].split(" seed ")[1]
    assert f"seed {seed}: resuming from" in (tmp_path / "worker1.log").read_text()
    assert sorted(p.name for p in (out / NAME).iterdir()) == ["seed0", "seed1", "seed2"]
    rows = json.loads((out / "results.json").read_text())
    assert rows[0]["runs"] == 3


def test_sharing_options_need_a_storage(tmp_path, capsys):
    args = ["reproduce", "--config", str(COORD), "--out", str(tmp_path / "r"), "--worker"]
    assert main(args) == 2
    assert (
        "error: --worker shares a grid through --storage URL; pass one" in capsys.readouterr().err
    )
    assert main([*args[:-1], "--heartbeat", "5"]) == 2
    assert "error: --heartbeat shares a grid through --storage URL" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_an_unreachable_storage_is_one_error_line(tmp_path, capsys):
    unreachable = "postgresql://nobody@127.0.0.1:1/none"
    args = ["reproduce", "--config", str(COORD), "--out", str(tmp_path / "r"), "--storage",
            unreachable]  # fmt: skip
    assert main(args) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and error[0].startswith("error: cannot reach the grid storage")


def test_a_cell_whose_run_failed_is_run_again_by_the_next_command(tmp_path):
    from lit_attention.runs.grid import _work_shared

    url = f"sqlite:///{tmp_path / 'grid.db'}"
    definition = {"cells": ["a seed 0", "a seed 1", "a seed 2"], "settings": ["dataset"],
                  "extra": [], "out": str(tmp_path)}  # fmt: skip
    ran: list[int] = []

    def run_cell(cell: int, failing: int | None = None) -> float:
        ran.append(cell)
        if cell == failing:
            raise RuntimeError("disk full")
        return 0.5  # the run's success rate, told to its trial

    with pytest.raises(RuntimeError, match="disk full"):
        _work_shared(definition, lambda cell: run_cell(cell, failing=1), url, 1, print)
    assert ran == [0, 1]
    ran.clear()
    _work_shared(definition, run_cell, url, 1, print)  # the same command again
    assert sorted(ran) == [1, 2]


def test_a_worker_killed_before_its_first_beat_leaves_its_cell_to_the_next(tmp_path, monkeypatch):
    import lit_attention.runs.grid as grid

    url = f"sqlite:///{tmp_path / 'grid.db'}"
    definition = {"cells": ["a seed 0"], "settings": ["dataset"], "extra": [],
                  "out": str(tmp_path)}  # fmt: skip

    def killed(*_):  # the kill lands just after the worker took its trial
        raise KeyboardInterrupt

    ran: list[int] = []

    def run_cell(cell: int) -> float:
        ran.append(cell)
        return 1.0

    with monkeypatch.context() as patched:
        patched.setattr(grid, "_held_before", killed)
        with pytest.raises(KeyboardInterrupt):
            grid._work_shared(definition, run_cell, url, 1, print)
    # The next worker waits out the grace period, then takes the cell (a cell held forever
    # would keep it waiting: it runs in a thread the test gives up on).
    next_worker = threading.Thread(
        target=grid._work_shared, args=(definition, run_cell, url, 1, print), daemon=True
    )
    next_worker.start()
    next_worker.join(60)
    assert not next_worker.is_alive() and ran == [0]


def test_a_storage_hiccup_does_not_stop_the_heartbeat():
    from lit_attention.runs.grid import _beating

    class Flaky:
        beats = 0

        def record_heartbeat(self, trial_id: int) -> None:
            self.beats += 1
            if self.beats == 1:
                raise ConnectionError("server closed the connection unexpectedly")

    storage = Flaky()
    with _beating(storage, 0, 0.01):
        time.sleep(0.2)
    assert storage.beats > 2
