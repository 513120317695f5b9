"""End to end: every config trains, rollouts and `evaluate` report, DDP, bad input."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from lit_attention.cli import main
from tests.tiny import logged_events, tiny_config, tiny_override

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted(c for c in (ROOT / "configs").glob("*.yaml") if c.name != "base.yaml")
RESULT_KEYS = {"success_rate", "mean_final_distance", "threshold_curve", "episodes"}
EPISODE_KEYS = {"final_distance", "min_distance", "success"}


def test_configs_cover_the_thesis_table():
    names = {c.stem for c in CONFIGS}
    assert "quickstart" in names and "relative_baseline" in names
    assert len([n for n in names if n.startswith("full_")]) == 6
    table = [n for n in names if re.fullmatch(r"attention_(v1|v2|tile|coord)_\d+x\d+", n)]
    assert len(table) == 8


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: p.stem)
def test_every_config_runs_fast_dev_run(
    config, tiny_dataset, tiny_dsae, tiny_stn, tiny_agent, tmp_path, capsys
):
    args = tiny_config(config, tiny_dataset, tmp_path)
    if "agent:" in config.read_text():
        args += ["--model.agent", str(tiny_agent), "--model.algo", "ppo"]
    if "dsae_checkpoint" in config.read_text():
        args += ["--model.dsae_checkpoint", str(tiny_dsae)]
    if "stn_checkpoint" in config.read_text():
        args += ["--model.stn_checkpoint", str(tiny_stn)]
    if config.stem == "dsae":  # not a policy: it keeps its own callbacks and rolls nothing out
        args = ["--config", str(config), "--data.root", str(tiny_dataset),
                "--model.keypoints", "4", "--trainer.default_root_dir", str(tmp_path),
                "--trainer.logger.init_args.save_dir", str(tmp_path / "runs")]  # fmt: skip
    assert main(["fit", *args, "--trainer.fast_dev_run", "1"]) == 0
    if config.stem != "dsae":
        assert "validation rollouts epoch 0" in capsys.readouterr().out


@pytest.fixture(scope="module")
def trained_run(tiny_dataset, tmp_path_factory):
    """One epoch of CoordConv hard attention with a rollout; returns its log directory."""
    tmp_path = tmp_path_factory.mktemp("run")
    args = tiny_config(ROOT / "configs/attention_coord_32x24.yaml", tiny_dataset, tmp_path)
    assert main(["fit", *args, "--trainer.max_epochs", "1"]) == 0
    (log_dir,) = (tmp_path / "runs" / "attention_coord_32x24").iterdir()
    return log_dir


def test_fit_saves_config_checkpoint_media_and_result(trained_run):
    assert (trained_run / "config.yaml").is_file()
    assert list((trained_run / "checkpoints").glob("best-*.ckpt"))
    assert list((trained_run / "rollouts").glob("epoch_*.gif"))
    result = json.loads((trained_run / "result.json").read_text())
    assert set(result) >= RESULT_KEYS and len(result["episodes"]) == 3  # every test episode
    events = logged_events(trained_run)
    tags = set(events.Tags()["scalars"])
    assert {
        "train/loss",
        "val/loss",
        "val_rollout/success_rate",
        "val_rollout/final_distance",
        *(f"val/mse_{name}" for name in ("vx", "vy", "vz", "rx", "ry", "rz")),
    } <= tags
    assert not any(tag.startswith("rollout/") for tag in tags)  # no test-set numbers in training
    assert {"val_rollout/episode", "val_rollout/animation"} <= set(events.Tags()["images"])


@pytest.mark.parametrize(
    "extra", [[], ["--test-distractors", "random"], ["--test-seed", "5", "--trajectories", "3"]]
)
def test_evaluate_writes_documented_result(trained_run, tmp_path, extra, capsys):
    (ckpt,) = (trained_run / "checkpoints").glob("best-*.ckpt")
    out = tmp_path / "result.json"
    args = ["evaluate", "--ckpt", str(ckpt), "--trajectories", "2", "--out", str(out), "--quiet"]
    assert main(args + extra) == 0
    result = json.loads(out.read_text())
    assert set(result) >= RESULT_KEYS
    episodes = result["episodes"]
    assert len(episodes) == (3 if "--test-seed" in extra else 2)
    assert all(set(e) >= EPISODE_KEYS for e in episodes)
    # the summary is the episodes' own: success is the task's rule (3 cm), the curve there the rate
    threshold = result["success_threshold_m"]
    assert threshold == 0.03
    assert all(e["success"] == (e["final_distance"] < threshold) for e in episodes)
    assert result["success_rate"] == sum(e["success"] for e in episodes) / len(episodes)
    assert result["threshold_curve"][f"{threshold:.3f}"] == result["success_rate"]
    assert result["mean_final_distance"] == pytest.approx(
        sum(e["final_distance"] for e in episodes) / len(episodes)
    )
    assert result["threshold_curve"]["0.450"] >= result["threshold_curve"]["0.030"]
    # the options are recorded, so a report never mixes settings
    assert result["test_distractors"] == ("random" if "random" in extra else "dataset")
    assert result["test_seed"] == (5 if "--test-seed" in extra else None)


def test_evaluate_refuses_an_out_it_cannot_write_before_rolling_out(
    trained_run, tmp_path, capsys, monkeypatch
):
    import lit_attention.runs.evaluation as evaluation

    monkeypatch.setattr(evaluation, "evaluate_checkpoint", None)  # never reached
    (ckpt,) = (trained_run / "checkpoints").glob("best-*.ckpt")
    (tmp_path / "a_file").write_text("")
    for out, message in [
        (tmp_path, f"--out {tmp_path} is a folder; name the file to write"),
        (tmp_path / "a_file" / "r.json", f"--out {tmp_path / 'a_file' / 'r.json'} cannot be "
         f"written: {tmp_path / 'a_file'} is not a writable folder"),
    ]:  # fmt: skip
        assert main(["evaluate", "--ckpt", str(ckpt), "--out", str(out), "--quiet"]) == 2
        assert capsys.readouterr().err.strip() == f"error: {message}"


def test_evaluate_films_the_first_episodes(trained_run, tmp_path, capsys):
    from PIL import Image

    (ckpt,) = (trained_run / "checkpoints").glob("best-*.ckpt")
    out = tmp_path / "result.json"
    args = ["evaluate", "--ckpt", str(ckpt), "--trajectories", "2", "--out", str(out)]
    assert main([*args, "--films", "1", "--quiet"]) == 0
    printed = capsys.readouterr().out.split("wrote 1 films: ")[1].split("\n")[0]
    assert printed == f"{tmp_path / 'result_film_00.gif'}, {tmp_path / 'result_film_00.png'}"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "result.json", "result_film_00.gif", "result_film_00.png",
    ]  # fmt: skip
    with Image.open(tmp_path / "result_film_00.gif") as animation:
        steps = json.loads(out.read_text())["steps"]
        assert animation.n_frames == steps + 1  # every observation, the last one included
    strip = Image.open(tmp_path / "result_film_00.png")
    assert strip.size == (8 * 2 * 64, 2 * 48)  # 8 frames of the 64x48 tiny scene, upscaled
    assert main([*args, "--films", "-1"]) == 2


def test_checkpoint_of_another_family_is_refused(trained_run, tiny_dataset, tmp_path, capsys):
    (ckpt,) = (trained_run / "checkpoints").glob("best-*.ckpt")
    args = tiny_config(ROOT / "configs/full_32x24.yaml", tiny_dataset, tmp_path)
    code = main(["fit", *args, "--trainer.max_epochs", "2", "--ckpt_path", str(ckpt)])
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert code != 0
    assert error == (
        "error: checkpoint holds a HardAttentionPolicy model, not a FullImagePolicy; "
        "load it with its own class or `lit-attention evaluate`"
    )


def test_a_policy_is_refused_on_another_tasks_dataset(trained_run, tmp_path, capsys):
    from lit_attention.data.generate import generate_dataset
    from tests.test_disc_task import TINY_DISC

    disc = generate_dataset(replace(TINY_DISC, demos=1, test_trajectories=1), tmp_path / "disc")
    (ckpt,) = (trained_run / "checkpoints").glob("best-*.ckpt")
    out = tmp_path / "result.json"
    code = main(["evaluate", "--ckpt", str(ckpt), "--data", str(disc), "--out", str(out)])
    assert code == 2 and not out.exists()
    assert capsys.readouterr().err.strip() == (
        f"error: the policy was trained on the reaching task but {disc} holds the "
        "disc-insertion task; evaluate it on a dataset of its own task"
    )


def test_bad_training_input_is_one_line_error(tiny_dataset, tmp_path, capsys):
    config = ROOT / "configs/attention_coord_32x24.yaml"
    cases = [
        (["--data.root", str(tmp_path / "nowhere"), "--data.scene", "scene9"], "scene9"),
        (["--model.encoding", "foo"], "unknown encoding 'foo'"),
        (["--model.window_width", "200"], "crop window 200x24 does not fit the 128x96 image"),
    ]
    for extra, fragment in cases:
        args = tiny_config(config, tiny_dataset, tmp_path)
        assert main(["fit", *args, "--trainer.fast_dev_run", "1", *extra]) != 0
        lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
        assert len(lines) == 1 and fragment in lines[0], lines
    assert not (tmp_path / "nowhere").exists()
    assert main(["evaluate", "--ckpt", str(tmp_path / "none.ckpt"), "--out", "x.json"]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow
def test_ddp_two_processes_roll_out_once_per_evaluation(tiny_dataset, tmp_path):
    args = tiny_config(ROOT / "configs/attention_coord_32x24.yaml", tiny_dataset, tmp_path)
    command = [
        str(Path(sys.executable).with_name("lit-attention")), "fit", *args,
        "--trainer.max_epochs", "2", "--trainer.strategy", "ddp", "--trainer.devices", "2",
        "--trainer.accelerator", "cpu",
    ]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    rollouts = [line.split(":")[0] for line in result.stdout.splitlines()
                if line.startswith("validation rollouts epoch")]  # fmt: skip
    assert rollouts == ["validation rollouts epoch 0", "validation rollouts epoch 1"]
    assert "final success rate" in result.stdout


def test_load_policy_dispatches_and_refuses_other_families(trained_run):
    from lit_attention.models.base import BasePolicy
    from lit_attention.models.baselines import FullImagePolicy
    from lit_attention.models.hard_attention import HardAttentionPolicy

    (ckpt,) = (trained_run / "checkpoints").glob("best-*.ckpt")
    assert isinstance(BasePolicy.load_policy(ckpt), HardAttentionPolicy)
    assert isinstance(HardAttentionPolicy.load_policy(ckpt), HardAttentionPolicy)
    with pytest.raises(
        ValueError, match="holds a HardAttentionPolicy model, not a FullImagePolicy"
    ):
        FullImagePolicy.load_policy(ckpt)


def test_checkpoint_selects_on_validation_rollouts_every_third_epoch(tiny_dataset, tmp_path):
    args = tiny_config(
        ROOT / "configs/attention_v2_32x24.yaml", tiny_dataset, tmp_path, every_n_epochs=3,
        monitor="val_rollout/success_rate", mode="max",
    )  # fmt: skip
    assert main(["fit", *args, "--trainer.max_epochs", "4"]) == 0
    (log_dir,) = (tmp_path / "runs" / "attention_v2_32x24").iterdir()
    (ckpt,) = (log_dir / "checkpoints").glob("best-*.ckpt")
    assert ckpt.name == "best-epoch=2.ckpt"  # the only epoch that rolled out
    import torch

    callbacks = torch.load(ckpt, weights_only=True)["callbacks"]
    monitors = {v["monitor"] for k, v in callbacks.items() if k.startswith("ModelCheckpoint")}
    assert monitors == {"val_rollout/success_rate", None}  # the best, and every epoch's
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(log_dir))
    events.Reload()
    steps = [event.step for event in events.Scalars("val_rollout/success_rate")]
    assert len(steps) == 1  # logged once, after epoch 2: no stale values on other epochs
    result = json.loads((log_dir / "result.json").read_text())
    assert result["training"]["kept_on"] == "val_rollout/success_rate"
    from lit_attention.report.records import load_records

    (record,), _ = load_records([log_dir])
    assert record.model == "attention_v2_32x24_rollout_select"  # its closed-loop row


@pytest.mark.slow
def test_reproduce_trains_every_seed_and_tabulates(tiny_dataset, tmp_path, capsys, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # everything goes to --out
    override = tiny_override(tiny_dataset, tmp_path)
    out = tmp_path / "results"
    args = ["reproduce", "--config", str(ROOT / "configs/attention_coord_32x24.yaml"),
            "--override", str(override), "--seeds", "0", "1", "--out", str(out),
            "--test-distractors", "dataset", "random",
            "--", "--trainer.max_epochs", "1"]  # fmt: skip
    assert main(args) == 0
    printed = capsys.readouterr().out
    name = "attention_coord_32x24+tiny"
    assert f"run 1/2 {name} seed 0: training" in printed and f"run 2/2 {name} seed 1" in printed
    assert f"wrote the table: {out / 'results.md'}" in printed
    paths = re.findall(rf"{re.escape(str(tmp_path))}[^\s;,()]*", printed)
    assert paths and all(Path(path).exists() for path in paths)  # none of seedN.partial
    rows = json.loads((out / "results.json").read_text())
    assert rows[0]["name"] == name and rows[0]["runs"] == 2
    assert rows[1]["name"] == f"{name} [random]"  # each best checkpoint, random distractors
    assert (out / name / "seed1" / "result_random.json").is_file()
    assert f"| {name} | 2 |" in (out / "results.md").read_text()
    assert sorted(p.name for p in (out / name).iterdir()) == ["seed0", "seed1"]  # no .partial
    result = json.loads((out / name / "seed0" / "result.json").read_text())
    assert Path(result["checkpoint"]).is_file()  # repointed at the renamed folder
    assert main(args) == 0  # finished runs are not trained again
    assert capsys.readouterr().out.count("done already") == 2
    # A run killed while it was tested reuses its finished fit (resuming last.ckpt would
    # train on); one killed before its first epoch restarts.
    killed, early = out / name / "seed1.partial", out / name / "seed0.partial"
    (out / name / "seed1").rename(killed)
    (killed / "result.json").unlink()
    trained = {p.name: p.stat().st_mtime_ns for p in (killed / "checkpoints").iterdir()}
    (out / name / "seed0").rename(early)
    shutil.rmtree(early / "checkpoints")
    (early / "result.json").unlink()
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "seed 1: fit finished already; testing its best checkpoint" in printed
    assert {p.name: p.stat().st_mtime_ns for p in (out / name / "seed1/checkpoints").iterdir()} == (
        trained
    )
    assert f"{name} seed 0: training" in printed
    assert sorted(p.name for p in (out / name).iterdir()) == ["seed0", "seed1"]
    # One killed mid-fit (no record of a finished fit) resumes from last.ckpt.
    (out / name / "seed1").rename(killed)
    (killed / "result.json").unlink()
    (killed / "fit_finished.json").unlink()
    assert main(args) == 0
    assert (
        f"seed 1: resuming from {killed / 'checkpoints' / 'last.ckpt'}" in capsys.readouterr().out
    )
    # One killed after its test, before its folder's rename, is only renamed.
    (out / name / "seed0").rename(early)
    result = json.loads((early / "result.json").read_text())
    result["checkpoint"] = result["checkpoint"].replace("/seed0/", "/seed0.partial/")
    (early / "result.json").write_text(json.dumps(result))
    assert main(args) == 0
    assert "seed 0: tested already" in capsys.readouterr().out
    result = json.loads((out / name / "seed0" / "result.json").read_text())
    assert Path(result["checkpoint"]).is_file()  # repointed at the renamed folder
    assert list(cwd.iterdir()) == []


def test_reproduce_names_an_unknown_key_before_any_run_trains(
    tiny_dataset, tmp_path, capsys, monkeypatch
):
    override = tiny_override(tiny_dataset, tmp_path)
    out = tmp_path / "results"
    args = ["reproduce", "--config", str(ROOT / "configs/attention_coord_32x24.yaml"),
            "--override", str(override), "--seeds", "0", "--out", str(out),
            "--", "--model.test_episode", "2"]  # fmt: skip
    assert main(args) != 0
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert ": unknown key 'model.test_episode'" in line, line
    assert line.endswith("; no run was started") and not out.exists()
    typo = tmp_path / "typo.yaml"
    typo.write_text("trainer:\n  max_epoch: 1\n")  # a typo in a config file, not after --
    # the good row comes first: the typo of the second is still found before it trains
    args = ["reproduce", "--config", str(ROOT / "configs/attention_coord_32x24.yaml"),
            "--override", str(override), "--override", str(typo), "--seeds", "0",
            "--out", str(out)]  # fmt: skip
    assert main(args) != 0
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error: attention_coord_32x24+typo: unknown key 'trainer.max_epoch'; "
                           "did you mean 'max_epochs'?"), line  # fmt: skip
    assert not out.exists()
    # a frozen part that is missing is found too: the rows' models are built before any trains
    monkeypatch.chdir(tmp_path)  # where the config's default DSAE checkpoint is not
    args = ["reproduce", "--config", str(ROOT / "configs/attention_coord_32x24.yaml"),
            "--config", str(ROOT / "configs/keypoint_controller.yaml"), "--override",
            str(override), "--seeds", "0", "--out", str(out)]  # fmt: skip
    assert main(args) != 0
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "keypoint_controller+" in line and "does not exist" in line, line
    assert not out.exists()


def test_a_setting_that_repeats_the_runs_own_episodes_is_copied_not_rolled_out(
    tmp_path, monkeypatch
):
    from dataclasses import replace

    from lit_attention.data.generate import generate_dataset
    from lit_attention.runs import grid
    from tests.conftest import TINY

    bare = generate_dataset(replace(TINY, distractors="none", demos=2), tmp_path / "bare")
    run = tmp_path / "run"
    run.mkdir()
    episodes = [{"success": True}, {"success": False}]
    main_result = {"checkpoint": "best.ckpt", "data": str(bare), "episodes": episodes,
                   "test_distractors": "dataset"}  # fmt: skip
    (run / "result.json").write_text(json.dumps(main_result))
    evaluated = []
    monkeypatch.setattr(grid, "evaluate_checkpoint", lambda *a, **k: evaluated.append(k))
    grid._evaluate_setting(run, "none", "result_none.json")  # the same episodes: copied
    assert json.loads((run / "result_none.json").read_text()) == {
        **main_result,
        "test_distractors": "none",
    }
    grid._evaluate_setting(run, "random", "result_random.json")  # other episodes: rolled out
    assert [call["test_distractors"] for call in evaluated] == ["random"]


def test_last_checkpoint_follows_the_last_epoch_not_the_best(tiny_dataset, tmp_path):
    import torch

    # mode "max" keeps epoch 0 as the best while val/loss falls: last.ckpt must still move on
    args = tiny_config(ROOT / "configs/full_32x24.yaml", tiny_dataset, tmp_path, every_n_epochs=99,
                       mode="max")  # fmt: skip
    assert main(["fit", *args, "--trainer.max_epochs", "3"]) == 0
    (run,) = (tmp_path / "runs" / "full_32x24").iterdir()
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["epoch"] == 2
    assert [p.name for p in (run / "checkpoints").glob("best-*.ckpt")] == ["best-epoch=0.ckpt"]


def test_a_finished_fit_is_reused_not_resumed(tiny_dataset, tmp_path):
    """A DAgger round or grid cell killed after its fit (while validated or tested) gets its
    fit back; resuming its last.ckpt would train on (Lightning keeps no ``should_stop``)."""
    from lit_attention.runs.training import FIT_FINISHED, build_fit, run_folder_args

    config = tiny_config(ROOT / "configs/attention_coord_32x24.yaml", tiny_dataset, tmp_path)
    args = [*config, *run_folder_args(tmp_path / "runs", "run", "v"), "--trainer.max_epochs", "1"]
    first = build_fit(args).fit_once(None)
    folder = tmp_path / "runs/run/v"
    assert json.loads((folder / FIT_FINISHED).read_text()) == first
    assert Path(first["best"]).is_file() and first["monitor"] == "val/loss"
    written = {p.name: p.stat().st_mtime_ns for p in (folder / "checkpoints").iterdir()}
    again = build_fit(args).fit_once(folder / "checkpoints/last.ckpt")
    assert again == first
    assert {p.name: p.stat().st_mtime_ns for p in (folder / "checkpoints").iterdir()} == written


@pytest.mark.parametrize(
    ("configs", "seeds", "message"),
    [
        (["configs/dsae.yaml", "configs/meta/dsae.yaml"], ["0"], "the run folder 'dsae'"),
        (["configs/dsae.yaml"], ["0", "1", "0"], "the seed '0' (--seeds names it twice)"),
    ],
)
def test_a_grid_refuses_two_cells_of_one_folder(tmp_path, capsys, configs, seeds, message):
    args = ["reproduce", *[a for c in configs for a in ("--config", str(ROOT / c))],
            "--seeds", *seeds, "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(args) == 2
    (error,) = capsys.readouterr().err.strip().splitlines()
    assert error.startswith("error: two cells of the grid would share ") and message in error
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["fit", "reproduce"])
def test_ctrl_c_during_a_fit_says_how_to_continue(
    command, tiny_dataset, tmp_path, capsys, monkeypatch
):
    """Lightning turns Ctrl-C inside its fit into ``sys.exit(1)``; both entry points still
    print how to continue and exit 130."""
    from callbacks.clock import FitClock

    def ctrl_c(*args) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(FitClock, "on_train_batch_start", ctrl_c, raising=False)
    config = tiny_config(ROOT / "configs/attention_coord_32x24.yaml", tiny_dataset, tmp_path)
    if command == "fit":
        args = ["fit", *config]
        hint = (
            "a fit that saved an epoch continues with --ckpt_path "
            "RUN/checkpoints/last.ckpt (RUN: its run folder)"
        )
    else:
        args = ["reproduce", "--config", config[1], "--override", config[3], "--seeds", "0",
                "--out", str(tmp_path / "results")]  # fmt: skip
        hint = "rerun with the same command to continue"
    assert main(args) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == f"error: interrupted; {hint}"


def test_a_missing_dataset_is_announced_and_its_interrupted_generation_resumes(
    tmp_path, capsys, monkeypatch
):
    from lit_attention.data import generate

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("datamodules.demonstrations.generate_dataset", ctrl_c)
    typo = tmp_path / "scene_1"
    args = ["fit", "--config", str(ROOT / "configs/attention_coord_32x24.yaml"),
            "--data.root", str(typo), "--trainer.logger", "false"]  # fmt: skip
    assert main(args) == 130
    err = capsys.readouterr().err
    assert f"no dataset at {typo}: generating 150 demonstrations (reaching scene1, scene " in err
    assert "about 194 MB and " in err and "Ctrl-C stops it, and the same command resumes it" in err
    assert err.strip().splitlines()[-1] == (
        f"error: interrupted while generating {typo}; the same command resumes it (the "
        "finished demonstrations are kept)"
    )
    assert generate.FRAMES_PER_DEMO * 150 == 5250  # the thesis's Scene 1 frames


def test_a_dataset_without_test_trajectories_is_refused_before_training(tmp_path, capsys):
    from dataclasses import replace

    from lit_attention.data.generate import generate_dataset
    from tests.conftest import TINY

    data = generate_dataset(replace(TINY, test_trajectories=0), tmp_path / "no_tests")
    config = tiny_config(ROOT / "configs/attention_coord_32x24.yaml", data, tmp_path)
    assert main(["fit", *config]) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error == (
        f"error: the dataset {data} stores no test trajectories, which a fit's best checkpoint "
        "is evaluated on; generate it with --test-trajectories N (N >= 1)"
    )
    assert not list(tmp_path.rglob("*.ckpt"))  # nothing was trained
    assert not list((tmp_path / "runs").rglob("version_*"))  # and no empty run is left
    from lit_attention.data.cache import open_dataset
    from lit_attention.eval.episodes import test_episodes

    with pytest.raises(ValueError, match="stores no test trajectories .* --test-seed S to draw"):
        test_episodes(open_dataset(data))  # what evaluate --data says of it


def test_too_few_demonstrations_are_refused_before_a_dataset_is_generated(tmp_path, capsys):
    root = tmp_path / "new"
    args = ["fit", "--config", str(ROOT / "configs/quickstart.yaml"), "--data.root", str(root),
            "--data.demos", "4", "--trainer.max_epochs", "1"]  # fmt: skip
    assert main(args) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error.startswith(f"error: no dataset at {root} and cannot generate one: --data.demos 4")
    assert "is too few to split 80/10/10 (at least" in error
    assert not root.exists()
