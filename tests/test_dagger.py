"""DAgger: relabelled rollouts, aggregated dataset versions, rounds, resumption, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from datamodules.demonstrations import DemonstrationDataModule
from lit_attention import keys
from lit_attention.common.checkpoints import read_checkpoint
from lit_attention.data.cache import open_dataset
from lit_attention.eval.episodes import draw_episodes
from lit_attention.eval.relabel import ExpertMixture, collect
from lit_attention.preprocess import DataRequest, InputSpec
from lit_attention.runs.dagger import ROUNDS, ROUNDS_TABLE, DaggerConfig, DaggerError, run_dagger
from lit_attention.sim.expert import ExpertPolicy, expert_action
from lit_attention.sim.scenes import get_scene
from tests.tiny import tiny_override

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/attention_coord_32x24.yaml"


class Still:
    """A policy that never moves: its rollouts are easy to predict."""

    def reset(self) -> None:
        pass

    def act(self, observation) -> np.ndarray:
        return np.zeros(6)


def test_collected_frames_are_labelled_by_the_expert(tiny_dataset):
    dataset = open_dataset(tiny_dataset)
    specs = draw_episodes(dataset, 2, seed=11)
    demos, rollouts = collect(Still(), dataset.task.with_steps(5), specs, beta=0.0, seed=11)
    target = get_scene(dataset.scene).target_point()
    for demo in demos:
        poses = demo[keys.CAMERA_POSE].astype(np.float64)
        assert len(poses) == 6 and np.allclose(poses, poses[0])  # it stood still, 5 steps
        expected = [expert_action(p[:3], p[3:], target) for p in poses]
        np.testing.assert_allclose(demo[keys.ACTION], expected, atol=1e-6)
        assert not demo[keys.IS_BACKTRACK].any()
    assert not any(r["success"] for r in rollouts)
    # with beta 1 the expert moves the camera, and the frames follow its path
    demos, _ = collect(Still(), dataset.task.with_steps(5), specs, beta=1.0, seed=11)
    moved = demos[0][keys.CAMERA_POSE][1:, :3] - demos[0][keys.CAMERA_POSE][:-1, :3]
    np.testing.assert_allclose(moved, 0.05 * demos[0][keys.ACTION][:-1, :3], atol=1e-5)


def test_the_mixture_draws_per_episode():
    expert, rng = ExpertPolicy(), np.random.default_rng(0)
    mixture = ExpertMixture(Still(), expert, 0.5, rng)
    obs = {
        keys.CAMERA_POSE: np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32),
        keys.TARGET_POINT: np.zeros(3, np.float32),
    }
    moves = [bool(np.any(mixture.act(obs))) for _ in range(200)]
    assert 60 < sum(moves) < 140  # about half the steps are the expert's


@pytest.fixture(scope="module")
def dagger_run(tiny_dataset, tmp_path_factory):
    """Two DAgger rounds of one epoch each on the tiny dataset, killed once in round 1."""
    tmp = tmp_path_factory.mktemp("dagger")
    override = tiny_override(tiny_dataset, tmp)
    config = DaggerConfig(
        configs=(str(CONFIG), str(override)), rounds=2, episodes=2, beta=0.5, val_episodes=2,
        fit_args=("--trainer.max_epochs", "1", "--trainer.enable_progress_bar", "false"),
    )  # fmt: skip
    out = tmp / "out"
    import lit_attention.runs.dagger as dagger

    real, calls = dagger._train_round, []

    def killed_in_round_2(config, round_, *args):
        calls.append(round_)
        if round_ == 2 and calls.count(2) == 1:
            raise KeyboardInterrupt  # as a kill would, after round 2's data was written
        return real(config, round_, *args)

    dagger._train_round = killed_in_round_2
    try:
        with pytest.raises(KeyboardInterrupt):
            run_dagger(config, out, workers=1, log=lambda line: None)
        assert len(json.loads((out / ROUNDS).read_text())["rounds"]) == 2
        lines: list[str] = []
        summary = run_dagger(config, out, workers=1, log=lines.append)
    finally:
        dagger._train_round = real
    return out, summary, calls, lines


def test_dagger_resumes_at_the_round_it_was_in(dagger_run):
    out, summary, calls, lines = dagger_run
    assert calls == [0, 1, 2, 2]  # rounds 0 and 1 were not trained again
    state = json.loads((out / ROUNDS).read_text())
    assert [row["round"] for row in state["rounds"]] == [0, 1, 2]
    assert summary["episodes_count"] == 3 and len(summary["rounds"]) == 3
    assert "test trajectories after round 2" in lines[-1]
    assert all(row["val_success_rate"] * 2 in (0, 1, 2) for row in state["rounds"])  # 2 episodes
    table = (out / ROUNDS_TABLE).read_text().splitlines()
    assert len(table) == 2 + 3 and table[-1].startswith("| 2 | ")  # a header and each round


def test_dagger_refuses_other_options_in_a_runs_folder(dagger_run):
    out, _, _, _ = dagger_run
    state = json.loads((out / ROUNDS).read_text())
    definition = state["definition"]
    other = DaggerConfig(
        configs=tuple(definition["configs"]), rounds=2, episodes=2, beta=0.9, val_episodes=2,
        fit_args=tuple(definition["fit_args"]),
    )  # fmt: skip
    with pytest.raises(DaggerError, match=r"other parameters \(beta: 0.5 there, 0.9 here\)"):
        run_dagger(other, out, workers=1, log=lambda line: None)
    assert json.loads((out / ROUNDS).read_text()) == state  # the run's record is untouched


@pytest.mark.slow
def test_a_warm_start_begins_each_round_from_the_previous_rounds_best_weights(
    tiny_dataset, tmp_path, monkeypatch
):
    from lightning.pytorch import Trainer

    starts, real_fit = [], Trainer.fit

    def recording_fit(trainer, model, *args, **kwargs):
        starts.append({k: v.clone() for k, v in model.state_dict().items()})
        return real_fit(trainer, model, *args, **kwargs)

    monkeypatch.setattr(Trainer, "fit", recording_fit)
    config = DaggerConfig(
        configs=(str(CONFIG), str(tiny_override(tiny_dataset, tmp_path))), rounds=1,
        episodes=1, val_episodes=1, warm_start=True,
        fit_args=("--trainer.max_epochs", "1", "--trainer.enable_progress_bar", "false"),
    )  # fmt: skip
    summary = run_dagger(config, tmp_path / "out", workers=1, log=lambda line: None)
    round_0_best = read_checkpoint(summary["rounds"][0]["checkpoint"])["state_dict"]
    assert len(starts) == 2 and set(starts[1]) == set(round_0_best)
    assert all(torch.equal(starts[1][k], round_0_best[k]) for k in round_0_best)
    assert not all(torch.equal(starts[0][k], round_0_best[k]) for k in round_0_best)  # it trained


def test_dagger_adds_training_demonstrations_only(dagger_run, tiny_dataset):
    out, _, _, _ = dagger_run
    base = open_dataset(tiny_dataset)
    versions = [open_dataset(out / "data" / f"round_{r}") for r in (1, 2)]
    assert [v.num_demos for v in versions] == [12, 14] and versions[1].base_demos == 10
    rounds = versions[1].manifest["aggregation"]["rounds"]
    assert [r["demos"] for r in rounds] == [[10, 12], [12, 14]]
    assert [r["beta"] for r in rounds] == [0.5, 0.25] and rounds[0]["seed"] == 11
    assert rounds[1]["episodes"] == [2, 4]  # fresh start offsets each round
    assert (out / "data/round_2/test_trajectories.json").read_bytes() == (
        tiny_dataset / "test_trajectories.json"
    ).read_bytes()
    np.testing.assert_array_equal(  # the base dataset's frames come first, unchanged
        np.asarray(versions[1].arrays[keys.IMAGE][: len(base)]), np.asarray(base.arrays[keys.IMAGE])
    )
    splits = {}
    for root in (tiny_dataset, out / "data/round_2"):
        datamodule = DemonstrationDataModule(root=str(root))
        datamodule.use(DataRequest(InputSpec(kind="relative")))
        datamodule.setup()
        splits[root] = {n: len(datamodule.split(n)) for n in ("train", "val", "test")}
    grown, original = splits[out / "data/round_2"], splits[tiny_dataset]
    assert grown["val"] == original["val"] and grown["test"] == original["test"]
    added = len(versions[1]) - len(base)
    assert grown["train"] == original["train"] + added


def test_a_version_is_not_built_on_edited_test_trajectories(tiny_dataset, tmp_path):
    import shutil

    from lit_attention.data.aggregate import aggregate
    from lit_attention.data.cache import ARRAY_FILES, DatasetError

    root = Path(shutil.copytree(tiny_dataset, tmp_path / "base"))
    tests = json.loads((root / "test_trajectories.json").read_text())
    tests[0]["start_offset"][0] += 0.1
    (root / "test_trajectories.json").write_text(json.dumps(tests))
    base = open_dataset(root, verify=False)  # as DAgger opens it
    first = base.demo_slices()[0]
    demo = {key: np.asarray(base.arrays[key][first]) for key in ARRAY_FILES
            if key != keys.DEMO_INDEX}  # fmt: skip
    with pytest.raises(DatasetError, match="test_trajectories.json does not match its checksum"):
        aggregate(base, [demo], [base.demos[0]], {}, tmp_path / "version")
    assert not (tmp_path / "version").exists()


def test_fresh_test_episodes_refuse_a_rounds_seed_on_another_dataset(dagger_run, tiny_dataset):
    from lit_attention.runs.evaluation import evaluate_checkpoint

    out, _, _, _ = dagger_run
    (ckpt,) = (out / "rounds" / "round_1" / "checkpoints").glob("best-*.ckpt")
    with pytest.raises(ValueError, match="test seed 11 drew the episodes that DAgger added"):
        evaluate_checkpoint(ckpt, data=tiny_dataset, trajectories=1, test_seed=11, out=None)


def test_dagger_refuses_validation_rollouts_from_its_own_seed(tiny_dataset, tmp_path):
    seed = tmp_path / "seed.yaml"
    seed.write_text(
        "trainer:\n  callbacks:\n    - class_path: callbacks.rollout.RolloutEvaluation\n"
        "      init_args:\n        seed: 12\n        episodes: 1\n"
    )
    config = DaggerConfig(configs=(str(CONFIG), str(tiny_override(tiny_dataset, tmp_path)),
                                   str(seed)), rounds=1, episodes=1, seed=12)  # fmt: skip
    with pytest.raises(DaggerError, match="validation rollouts draw from seed 12, DAgger's"):
        run_dagger(config, tmp_path / "out", workers=1, log=lambda line: None)
    assert not (tmp_path / "out").exists()  # refused before anything was written
    unkept = replace(config, seed=11)  # and its callbacks keep no monitored checkpoint
    with pytest.raises(DaggerError, match="needs a ModelCheckpoint with a monitor"):
        run_dagger(unkept, tmp_path / "out", workers=1, log=lambda line: None)
    assert not (tmp_path / "out").exists()


def test_a_run_killed_in_round_0_refuses_other_options(tiny_dataset, tmp_path, monkeypatch):
    import lit_attention.runs.dagger as dagger

    def killed(*_):
        raise KeyboardInterrupt

    config = DaggerConfig(configs=(str(CONFIG), str(tiny_override(tiny_dataset, tmp_path))),
                          rounds=1, episodes=1)  # fmt: skip
    with monkeypatch.context() as patched:
        patched.setattr(dagger, "_train_round", killed)
        with pytest.raises(KeyboardInterrupt):
            run_dagger(config, tmp_path / "out", workers=1, log=lambda line: None)
    other = DaggerConfig(configs=config.configs, rounds=1, episodes=1,
                         fit_args=("--seed_everything", "5"))  # fmt: skip
    with pytest.raises(DaggerError, match="holds a DAgger run with other parameters"):
        run_dagger(other, tmp_path / "out", workers=1, log=lambda line: None)


def test_dagger_refuses_fewer_rounds_than_its_folder_finished(dagger_run):
    out, _, _, _ = dagger_run
    definition = json.loads((out / ROUNDS).read_text())["definition"]
    fewer = DaggerConfig(
        configs=tuple(definition["configs"]), rounds=1, episodes=2, beta=0.5, val_episodes=2,
        fit_args=tuple(definition["fit_args"]),
    )  # fmt: skip
    with pytest.raises(DaggerError, match="holds 2 rounds after round 0; --rounds 1 would"):
        run_dagger(fewer, out, workers=1, log=lambda line: None)


def _dagger_cli(*args: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "lit_attention", "dagger", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--rounds", "0", "--episodes", "2"], "--rounds must be at least 1, got 0"),
        (["--rounds", "1", "--episodes", "0"], "--episodes must be at least 1, got 0"),
        (["--rounds", "1", "--episodes", "2", "--beta", "1.5"], "--beta must be in 0..1"),
        (["--rounds", "1", "--episodes", "2", "--seed", "7"], "--seed 7"),
        (["--rounds", "1", "--episodes", "2", "--seed", "2019"], "test seed"),
        (["--rounds", "1", "--episodes", "2", "--workers", "0"], "--workers must be at least 1"),
    ],
)
def test_bad_dagger_input_is_one_error_line(args, fragment, tiny_dataset, tmp_path):
    result = _dagger_cli("--config", str(CONFIG), *args, "--out", str(tmp_path / "out"),
                         "--", "--data.root", str(tiny_dataset))  # fmt: skip
    assert result.returncode == 2, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and fragment in errors[0], result.stderr
    assert not (tmp_path / "out").exists()  # no empty folder left behind


def test_a_round_whose_loss_became_nan_is_one_error_line(tmp_path, capsys, monkeypatch):
    import lit_attention.runs.dagger as dagger
    from callbacks.guard import NonFiniteError
    from lit_attention.cli import main

    def diverged(*args, **kwargs):
        raise NonFiniteError("the training loss became nan at step 3")

    monkeypatch.setattr(dagger, "run_dagger", diverged)
    args = ["dagger", "--config", str(CONFIG), "--rounds", "1", "--episodes", "2", "--out",
            str(tmp_path / "out")]  # fmt: skip
    assert main(args) == 2
    (error,) = capsys.readouterr().err.strip().splitlines()
    assert error == "error: the training loss became nan at step 3"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["recurrent_coord_32x24", "keypoint_controller"])
def test_dagger_runs_for_sequence_and_frozen_feature_families(
    name, tiny_dataset, tiny_dsae, tmp_path
):
    config = ROOT / "configs" / f"{name}.yaml"
    fit_args = ["--trainer.max_epochs", "1", "--trainer.enable_progress_bar", "false"]
    if "dsae_checkpoint" in config.read_text():
        fit_args += ["--model.dsae_checkpoint", str(tiny_dsae)]
    dagger = DaggerConfig(
        configs=(str(config), str(tiny_override(tiny_dataset, tmp_path))), rounds=1,
        episodes=1, val_episodes=1, fit_args=tuple(fit_args),
    )  # fmt: skip
    summary = run_dagger(dagger, tmp_path / "out", workers=1, log=lambda line: None)
    (first, second) = summary["rounds"]
    assert second["added_demos"] == 1  # one rollout, one new demonstration (or sequence)
    assert second["training_frames"] == first["training_frames"] + 30  # 29 steps, 30 frames
    assert second["expert_labels"] == first["expert_labels"] + 30


def _test_result(wins: list[bool], data: str = "data/d") -> str:
    episodes = [{"success": w} for w in wins]
    return json.dumps({"data": data, "success_rate": sum(wins) / len(wins), "episodes": episodes})


def test_the_drift_correction_table_takes_a_runs_last_round_from_its_own_result(tmp_path):
    """docs/drift_correction.py: rounds evaluated afterwards (``round_K_test.json``) and, for
    the last round, the run's own test (``result.json``), beside a grid's cell with the frames
    of its dataset."""
    run = tmp_path / "dagger_c32_s0"
    run.mkdir()
    rounds = [{"round": 0, "expert_labels": 100}, {"round": 1, "expert_labels": 130}]
    (run / "rounds.json").write_text(json.dumps({"rounds": rounds}))
    (run / "round_0_test.json").write_text(_test_result([True, False, False, False]))
    (run / "result.json").write_text(_test_result([True, True, True, False]))
    data = tmp_path / "data" / "d"
    data.mkdir(parents=True)
    (data / "manifest.json").write_text(json.dumps({"counts": {"samples": 90}}))
    cell = tmp_path / "results" / "dart04" / "attention_coord_32x24" / "seed0"
    cell.mkdir(parents=True)
    (cell / "result.json").write_text(_test_result([True, True, False, False]))
    result = subprocess.run(
        [sys.executable, "docs/drift_correction.py", "--models", "attention_coord_32x24",
         "--grid", f"DART 0.4={tmp_path / 'results' / 'dart04'}",
         "--dagger", f"DAgger={tmp_path}/dagger_{{model}}_s{{seed}}",
         "--out", str(tmp_path / "figure.png")],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    rows = [line for line in result.stdout.splitlines() if line.startswith("| DA")]
    assert rows[0].startswith("| DART 0.4 | 90 | 50.0 +/- 0.0 (50)")
    assert rows[1].startswith("| DAgger round 0 | 100 | 25.0 +/- 0.0 (25)")
    assert rows[2].startswith("| DAgger round 1 | 130 | 75.0 +/- 0.0 (75)")
    assert (tmp_path / "figure.png").read_bytes()[:4] == b"\x89PNG"
