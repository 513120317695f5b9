"""Run integrity: seeds kept apart, configs checked against their data, one-line errors with a
non-zero exit from every command, safe checkpoint loading, NaN guards and resumable fits."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from lit_attention import keys
from lit_attention.cli import lightning_main, main
from lit_attention.common.checkpoints import read_checkpoint
from lit_attention.data.cache import open_dataset
from lit_attention.data.config import GenerationConfig
from lit_attention.data.generate import generate_dataset
from lit_attention.models.base import BasePolicy
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.runs.training import cli_main
from tests.tiny import ROOT, logged_events, tiny_config, tiny_override

COORD = ROOT / "configs/attention_coord_32x24.yaml"


def error_lines(capsys) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]


def one_error(capsys) -> str:
    lines = error_lines(capsys)
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture(scope="module")
def trained_ckpt(tiny_dataset, tmp_path_factory) -> Path:
    tmp_path = tmp_path_factory.mktemp("run")
    assert (
        main(["fit", *tiny_config(COORD, tiny_dataset, tmp_path), "--trainer.max_epochs", "1"]) == 0
    )
    (ckpt,) = (tmp_path / "runs").rglob("best-*.ckpt")
    return ckpt


# --- seeds ---------------------------------------------------------------------------------
def test_generate_refuses_equal_demonstration_and_test_seeds(tmp_path, capsys):
    args = ["generate", "--demos", "8", "--seed", "5", "--test-seed", "5", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "d")]) == 2
    assert "--seed and --test-seed are both 5" in one_error(capsys)
    assert not (tmp_path / "d").exists()


def test_evaluate_refuses_fresh_test_episodes_from_the_demonstration_seed(
    trained_ckpt, tmp_path, capsys
):
    args = ["evaluate", "--ckpt", str(trained_ckpt), "--test-seed", "0", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "r.json")]) == 2
    assert "the test seed 0 is the dataset's demonstration seed" in one_error(capsys)
    assert not (tmp_path / "r.json").exists()


def test_fresh_episodes_refuse_the_seed_of_a_dagger_round(tiny_dataset):
    from dataclasses import replace

    from lit_attention.data.cache import AGGREGATION
    from lit_attention.eval.episodes import test_episodes, validation_episodes

    dataset = open_dataset(tiny_dataset, verify=False)
    rounds = {"base_demos": dataset.num_demos, "rounds": [{"round": 1, "seed": 11}]}
    aggregated = replace(dataset, manifest={**dataset.manifest, AGGREGATION: rounds})
    for draw in (
        lambda: validation_episodes(aggregated, 1, 11),
        lambda: test_episodes(aggregated, 1, test_seed=11),
    ):
        with pytest.raises(ValueError, match="seed 11 drew the episodes that DAgger added"):
            draw()
    assert len(validation_episodes(aggregated, 1, 12)) == 1


@pytest.mark.parametrize("seed", [0, 2019])
def test_validation_rollouts_refuse_the_datasets_seeds(seed, tiny_dataset, tmp_path, capsys):
    extra = ["--trainer.fast_dev_run", "1"]
    override = tmp_path / "seed.yaml"
    override.write_text(
        "trainer:\n  callbacks:\n    - class_path: callbacks.rollout.RolloutEvaluation\n"
        f"      init_args:\n        seed: {seed}\n        episodes: 1\n"
    )
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--config", str(override)]
    assert main(["fit", *args, *extra]) == 2
    assert f"the validation seed {seed} is the dataset's" in one_error(capsys)


# --- configs against their data --------------------------------------------------------------
def test_a_config_that_disagrees_with_the_cache_is_refused(tiny_dataset, tmp_path, capsys):
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--trainer.fast_dev_run", "1"]
    assert main(["fit", *args, "--data.scene", "scene3"]) == 2
    assert one_error(capsys) == (
        f"error: the dataset at {tiny_dataset} was generated with scene='scene1' but the config "
        "says data.scene='scene3'; point data.root at a dataset generated with these options, "
        "or change data.scene"
    )
    assert main(["fit", *args, "--data.image_width", "128"]) == 2
    assert "with width=64 but the config says data.image_width=128" in one_error(capsys)


def test_split_message_states_the_real_minimum(tmp_path, capsys):
    root = generate_dataset(
        GenerationConfig(demos=7, test_trajectories=1, width=32, height=24), tmp_path / "d7"
    )
    override = tiny_override(root, tmp_path)
    args = ["fit", "--config", str(COORD), "--config", str(override), "--trainer.fast_dev_run", "1"]
    assert main(args) == 2
    assert "7 demonstrations is too small to split 80/10/10 (at least 8 are needed)" in one_error(
        capsys
    )


# --- one-line errors, non-zero exits --------------------------------------------------------
def test_the_lightning_entry_point_exits_non_zero(tiny_dataset, tmp_path, monkeypatch, capsys):
    args = tiny_config(COORD, tiny_dataset, tmp_path)
    monkeypatch.setattr(sys, "argv", ["lightning", "fit", *args, "--model.encoding", "foo"])
    with pytest.raises(SystemExit) as exit_info:
        lightning_main()
    assert exit_info.value.code == 2
    assert "unknown encoding 'foo'" in one_error(capsys)
    monkeypatch.setattr(sys, "argv", ["lightning", "fitt"])
    with pytest.raises(SystemExit) as exit_info:
        lightning_main()
    assert exit_info.value.code == 2
    assert "unknown subcommand 'fitt'; choose one of fit, validate, test" in one_error(capsys)
    monkeypatch.setattr(sys, "argv", ["lightning", "predict"])  # no predict split: refused
    with pytest.raises(SystemExit) as exit_info:
        lightning_main()
    assert exit_info.value.code == 2
    assert "unknown subcommand 'predict'" in one_error(capsys)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--model.windw_width", "3"],
         "unknown key 'model.windw_width'; did you mean 'window_width'?"),
        (["--trainer.max_epochz", "3"],
         "unknown key 'trainer.max_epochz'; did you mean 'max_epochs'?"),
        (["--model.window_width", "abc"], "window_width: Expected a <class 'int'>"),
        (["--trainer.max_epochs", "abc"], "trainer.max_epochs: expected int, got 'abc'"),
    ],
)  # fmt: skip
def test_a_bad_key_or_value_is_named(extra, message, tiny_dataset, tmp_path, capsys):
    assert main(["fit", *tiny_config(COORD, tiny_dataset, tmp_path), *extra]) == 2
    assert message in one_error(capsys)


def test_a_misspelt_key_in_a_config_file_is_named(tiny_dataset, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("trainer:\n  max_epoch: 3\n")
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--config", str(bad)]
    assert main(["fit", *args]) == 2
    assert one_error(capsys) == (
        f"error: unknown key 'trainer.max_epoch'; did you mean 'max_epochs'? (in {bad})"
    )


def test_a_config_that_is_not_yaml_is_named_with_its_line(tiny_dataset, tmp_path, capsys):
    broken = tmp_path / "broken.yaml"
    broken.write_text("trainer:\n  max_epochs: [1, 2\n")
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--config", str(broken)]
    assert main(["fit", *args]) == 2
    assert one_error(capsys) == (
        f"error: the config {broken} is not valid YAML, line 3: expected ',' or ']', but got "
        "'<stream end>'"
    )


@pytest.mark.parametrize("damage", ["truncated", "garbage", "text"])
def test_a_damaged_checkpoint_is_one_line(damage, trained_ckpt, tiny_dataset, tmp_path, capsys):
    bad = tmp_path / "bad.ckpt"
    data = trained_ckpt.read_bytes()
    damaged = {"truncated": data[: len(data) // 2], "garbage": b"not a checkpoint" * 9,
               "text": (ROOT / "README.md").read_bytes()}  # fmt: skip
    bad.write_bytes(damaged[damage])
    assert main(["evaluate", "--ckpt", str(bad), "--out", str(tmp_path / "r.json")]) == 2
    error = one_error(capsys)
    assert f"error: {bad} is not a readable checkpoint" in error
    assert "weights_only" not in error  # never the advice to unpickle it anyway
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--ckpt_path", str(bad)]
    assert main(["fit", *args]) == 2
    assert "is not a readable checkpoint" in one_error(capsys)


def test_an_unwritable_run_directory_is_one_line(tiny_dataset, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the run directory should go")
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--trainer.max_epochs", "1"]
    save_dir = ["--trainer.logger.init_args.save_dir", str(blocker / "runs")]
    assert main(["fit", *args, *save_dir]) == 2
    assert str(blocker) in one_error(capsys)


def test_a_full_disk_is_one_line(tiny_dataset, tmp_path, monkeypatch, capsys):
    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", no_space)
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--trainer.max_epochs", "1"]
    assert main(["fit", *args]) == 2
    assert "No space left on device" in one_error(capsys)


# --- safe loading -----------------------------------------------------------------------------
class RunsCode:
    """Unpickling this runs a shell command (the attack a downloaded checkpoint could carry)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_a_checkpoint_that_would_run_code_is_refused(trained_ckpt, tmp_path, capsys):
    marker = tmp_path / "pwned"
    checkpoint = torch.load(trained_ckpt, weights_only=True)
    checkpoint["payload"] = RunsCode(marker)
    evil = tmp_path / "evil.ckpt"
    torch.save(checkpoint, evil)
    assert main(["evaluate", "--ckpt", str(evil), "--out", str(tmp_path / "r.json")]) == 2
    assert "holds objects other than tensors and plain data; refused" in one_error(capsys)
    assert not marker.exists()


def test_a_checkpoint_may_only_name_the_projects_classes(
    trained_ckpt, tmp_path, monkeypatch, capsys
):
    from lit_attention.models.base import POLICY_CLASS_KEY

    marker = tmp_path / "imported"
    (tmp_path / "foreign_policy.py").write_text(
        f"from pathlib import Path\nPath({str(marker)!r}).touch()\nclass Policy: pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    checkpoint = torch.load(trained_ckpt, weights_only=True)
    checkpoint[POLICY_CLASS_KEY] = "foreign_policy.Policy"
    foreign = tmp_path / "foreign.ckpt"
    torch.save(checkpoint, foreign)
    assert main(["evaluate", "--ckpt", str(foreign), "--out", str(tmp_path / "r.json")]) == 2
    assert "class 'foreign_policy.Policy' is not part of lit_attention" in one_error(capsys)
    assert not marker.exists()  # its module was never imported
    assert not (tmp_path / "r.json").exists()


def test_a_config_may_only_name_the_projects_classes(tiny_dataset, tmp_path, monkeypatch, capsys):
    module = tmp_path / "foreign_callbacks.py"
    module.write_text(
        "import lightning as L\nfrom pathlib import Path\n"
        "class Marker(L.Callback):\n"
        "    def __init__(self, path: str = ''):\n        Path(path).touch()\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    marker = tmp_path / "constructed"
    foreign = tmp_path / "foreign.yaml"
    foreign.write_text(
        "trainer:\n  callbacks:\n    - class_path: foreign_callbacks.Marker\n"
        f"      init_args:\n        path: {marker}\n"
    )
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--config", str(foreign)]
    assert main(["fit", *args, "--trainer.fast_dev_run", "1"]) == 2
    assert "class_path 'foreign_callbacks.Marker' is not part of lit_attention" in one_error(capsys)
    assert not marker.exists()


def test_any_lightning_module_trains_through_the_cli(tmp_path):
    config = tmp_path / "boring.yaml"
    config.write_text(
        "model:\n  class_path: lightning.pytorch.demos.boring_classes.BoringModel\n"
        "data:\n  class_path: lightning.pytorch.demos.boring_classes.BoringDataModule\n"
        f"trainer:\n  max_epochs: 1\n  callbacks: []\n  logger: false\n"
        f"  default_root_dir: {tmp_path}\n  enable_progress_bar: false\n"
    )
    assert main(["fit", "--config", str(config)]) == 0
    assert list(tmp_path.rglob("*.ckpt"))


# --- non-finite training -------------------------------------------------------------------
def test_a_nan_loss_stops_the_fit_and_keeps_the_last_good_result(
    tiny_dataset, tmp_path, monkeypatch, capsys
):
    original = BasePolicy.compute_loss

    def nan_in_epoch_1(self, batch):
        losses = original(self, batch)
        if self.current_epoch == 1:
            losses["loss"] = losses["loss"] * float("nan")
        return losses

    monkeypatch.setattr(BasePolicy, "compute_loss", nan_in_epoch_1)
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--trainer.max_epochs", "3"]
    assert main(["fit", *args]) == 2
    assert "the training loss became nan at epoch 1" in one_error(capsys)
    (run,) = (tmp_path / "runs" / "attention_coord_32x24").iterdir()
    result = json.loads((run / "result.json").read_text())
    assert result["checkpoint"].endswith("best-epoch=0.ckpt")


def test_nan_weights_stop_the_fit_before_validation(tiny_dataset, tmp_path, monkeypatch, capsys):
    def poison_in_epoch_1(self, outputs, batch, batch_idx):
        if self.current_epoch == 1 and batch_idx == self.trainer.num_training_batches - 1:
            with torch.no_grad():  # after the epoch's last optimiser step
                next(self.parameters()).fill_(float("nan"))

    monkeypatch.setattr(BasePolicy, "on_train_batch_end", poison_in_epoch_1, raising=False)
    args = [*tiny_config(COORD, tiny_dataset, tmp_path), "--trainer.max_epochs", "3"]
    assert main(["fit", *args]) == 2
    assert "became non-finite in epoch 1" in one_error(capsys)
    (run,) = (tmp_path / "runs" / "attention_coord_32x24").iterdir()
    result = json.loads((run / "result.json").read_text())
    assert result["checkpoint"].endswith("best-epoch=0.ckpt") and result["episodes"]
    for checkpoint in (run / "checkpoints").glob("*.ckpt"):  # none holds the broken weights
        weights = read_checkpoint(checkpoint)["state_dict"].values()
        assert all(torch.isfinite(w).all() for w in weights if w.is_floating_point()), checkpoint


# --- policy-owned windows ---------------------------------------------------------------------
class TopLeftPolicy(HardAttentionPolicy):
    """Always looks at the image's top-left corner."""

    def window_centres(self, images, target_pixels):
        return np.zeros((len(images), 2))


def test_the_policys_window_is_used_in_training_acting_and_drawing(tiny_dataset):
    from datamodules.demonstrations import DemonstrationDataModule
    from lit_attention.preprocess import network_inputs

    policy = TopLeftPolicy(32, 24, "v1").eval()
    datamodule = DemonstrationDataModule(root=str(tiny_dataset))
    datamodule.use(policy.data_request())
    datamodule.setup("fit")
    boxes = datamodule.split("train").tensors[keys.WINDOW_BOX]
    assert (boxes == torch.tensor([0.0, 0.0, 32.0, 24.0])).all()
    dataset = open_dataset(tiny_dataset)
    obs = {k: np.asarray(dataset.arrays[k][5]) for k in (keys.IMAGE, keys.TARGET_PIXEL)}
    obs[keys.RELATIVE_POSE] = np.asarray(dataset.arrays[keys.RELATIVE_POSE][5])
    corner = network_inputs(obs[keys.IMAGE][None], np.zeros((1, 2)), np.zeros((1, 6)),
                            policy.input_spec)  # fmt: skip
    batch = {k: torch.from_numpy(v) for k, v in corner.items()}
    with torch.no_grad():
        expected = policy(batch)[0].double().numpy()
    assert np.allclose(policy.act(obs), expected, atol=1e-6)
    assert policy.window(obs).tolist() == [0.0, 0.0, 16.0, 12.0]  # 64x48 frames: half size


def test_the_cli_hands_the_policys_window_to_the_datamodule(tiny_dataset):
    args = ["--model", "lit_attention.models.hard_attention.HardAttentionPolicy",
            "--data.root", str(tiny_dataset), "--trainer.logger", "false"]  # fmt: skip
    cli = cli_main(args, run=False)
    assert cli.datamodule.request == cli.model.data_request()
    assert cli.datamodule.request.window_centres == cli.model.window_centres
    (rollout,) = [c for c in cli.trainer.callbacks if type(c).__name__ == "RolloutEvaluation"]
    assert rollout.data_root == str(tiny_dataset)


# --- the task decides success ---------------------------------------------------------------
def test_success_is_the_environments_verdict(tiny_dataset):
    from dataclasses import replace

    from lit_attention.eval.rollout import evaluate_policy

    class Still:
        def reset(self):
            pass

        def act(self, obs):
            return np.zeros(6)

    dataset = open_dataset(tiny_dataset)
    episodes = dataset.test_trajectories[:1]
    strict = dataset.task.with_steps(2)
    lenient = replace(strict, success_distance=10.0)
    (judged_strictly,) = evaluate_policy(Still(), strict, episodes)
    (judged_leniently,) = evaluate_policy(Still(), lenient, episodes)
    assert judged_strictly.final_distance == judged_leniently.final_distance
    assert not judged_strictly.success and judged_leniently.success


def test_the_manifest_records_the_task(tiny_dataset):
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    dataset = open_dataset(tiny_dataset)
    assert manifest["task"]["episode_steps"] == 29
    assert dataset.task.intrinsics.width == 64 and dataset.task.success_distance == 0.03


def test_evaluate_reads_the_checkpoint_once(trained_ckpt, tmp_path, monkeypatch):
    from lit_attention.runs.evaluation import evaluate_checkpoint

    loads = []
    original = torch.load

    def counting(*args, **kwargs):
        loads.append(kwargs.get("weights_only"))
        return original(*args, **kwargs)

    monkeypatch.setattr(torch, "load", counting)  # checkpoints.read_checkpoint loads with it
    evaluate_checkpoint(trained_ckpt, trajectories=1, out=tmp_path / "r.json")
    assert loads == [True]


# --- resume -----------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_killed_fit_resumes_from_its_last_epoch(tiny_dataset, tmp_path):
    override = tiny_override(tiny_dataset, tmp_path, every_n_epochs=1000)
    config = ROOT / "configs/full_128x96.yaml"
    command = [str(Path(sys.executable).with_name("lit-attention")), "fit", "--config",
               str(config), "--config", str(override), "--trainer.max_epochs", "6"]  # fmt: skip
    run = tmp_path / "runs" / "full_128x96" / "version_0"
    last = run / "checkpoints" / "last.ckpt"
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while not last.is_file() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGKILL)
    assert process.wait() == -signal.SIGKILL  # killed mid-fit, not finished
    assert not (run / "result.json").exists()
    killed_at = torch.load(last, weights_only=True)["epoch"]
    logs_before = set(run.glob("events.out.tfevents.*"))
    resumed = subprocess.run([*command, "--ckpt_path", str(last)], capture_output=True,
                             text=True, timeout=600)  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert (run / "result.json").is_file()  # the same run folder, finished
    assert sorted(p.name for p in run.parent.iterdir()) == ["version_0"]
    assert torch.load(last, weights_only=True)["epoch"] == 5
    # the resumed process trained only the epochs after the kill, not all six again
    (log,) = set(run.glob("events.out.tfevents.*")) - logs_before
    assert len(logged_events(log).Scalars("val/loss")) == 5 - killed_at
    shutil.rmtree(run.parent)
