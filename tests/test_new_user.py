"""What a new user meets: a clean working directory, refused abbreviations, errors that name
the option, quiet imports, defaults in --help."""

from __future__ import annotations

import subprocess
import sys

import pytest

from lit_attention.cli import build_parser, main
from tests.tiny import ROOT, tiny_config

COORD = ROOT / "configs/attention_coord_32x24.yaml"


@pytest.mark.parametrize(
    "command",
    [
        ["validate", "--trainer.logger", "false"],
        ["test", "--trainer.fast_dev_run", "1"],
        ["fit", "--trainer.fast_dev_run", "1"],
    ],
)
def test_a_run_without_a_run_folder_leaves_the_working_directory_alone(
    command, tiny_dataset, tmp_path, monkeypatch, capsys
):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    args = tiny_config(COORD, tiny_dataset, tmp_path)
    assert main([command[0], *args, "--trainer.default_root_dir", str(cwd), *command[1:]]) == 0
    assert list(cwd.iterdir()) == []  # no config.yaml, no rollouts/epoch_0000.gif
    untrained = "scores the model's untrained weights; pass --ckpt_path"
    assert (untrained in capsys.readouterr().err) == (command[0] != "fit")


def test_abbreviated_options_are_refused(tiny_dataset, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["generate", "--demo", "10", "--out", str(tmp_path / "x")])
    assert exit_.value.code == 2
    assert capsys.readouterr().err == (
        "error: unrecognized arguments: --demo 10 (see lit-attention generate --help)\n"
    )  # one line, not argparse's usage block
    assert not (tmp_path / "x").exists()
    args = tiny_config(COORD, tiny_dataset, tmp_path)
    assert main(["fit", *args, "--trainer.max_epoch", "1"]) == 2
    assert "unknown key 'trainer.max_epoch'; did you mean 'max_epochs'?" in capsys.readouterr().err


def test_help_shows_the_defaults():
    (generate,) = [
        p for name, p in build_parser()._subparsers._group_actions[0].choices.items()
        if name == "generate"
    ]  # fmt: skip
    text = " ".join(generate.format_help().split())
    assert (
        "number of demonstrations, at least 8 (a dataset is split 80/10/10 by "
        "demonstrations; default: 150 for reaching, 39 for disc insertion)"
    ) in text
    assert "seed of the demonstrations (default: 0)" in text


def test_a_checkpoint_path_that_is_a_run_directory_is_named_as_one(tiny_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "best-epoch=3.ckpt").write_bytes(b"")
    assert main(["evaluate", "--ckpt", str(run), "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert f"--ckpt {run} is a directory; pass a checkpoint file such as {run}/checkpoints" in err
    assert "evaluate:" not in err  # no progress bar before the inputs are checked
    assert not (tmp_path / "r.json").exists()


def test_a_missing_dsae_names_its_option_and_the_fix(tiny_dataset, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the config's default DSAE path does not exist here
    args = ["fit", "--config", str(ROOT / "configs/keypoint_controller.yaml"),
            "--data.root", str(tiny_dataset), "--trainer.fast_dev_run", "1"]  # fmt: skip
    assert main(args) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()[-1:]
    assert line.startswith("error: model.dsae_checkpoint runs/dsae/")
    assert "configs/dsae.yaml" in line and "--model.dsae_checkpoint" in line


def test_importing_the_simulator_prints_no_banner():
    code = "import lit_attention.sim.bullet"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0 and done.stdout == "" and done.stderr == ""


def test_a_fit_shows_none_of_the_known_warnings_nor_tips(tiny_dataset, tmp_path, recwarn, caplog):
    import logging
    import re

    from callbacks.quiet import KNOWN_WARNINGS, LIBRARY_LINES

    caplog.set_level(logging.INFO)
    args = tiny_config(COORD, tiny_dataset, tmp_path)
    assert main(["fit", *args, "--trainer.fast_dev_run", "1"]) == 0
    shown = [str(w.message) for w in recwarn]
    assert not [m for m in shown if any(re.search(known, m) for known in KNOWN_WARNINGS)]
    # Lightning's own info lines are captured (the parameter count is one), its noise is not
    assert "HardAttentionPolicy: 128,150 trainable parameters" in caplog.text
    assert not [line for line in LIBRARY_LINES if line in caplog.text]
    assert "FLOPs" not in caplog.text and "model summary" not in " ".join(shown)


def test_a_reader_that_stops_early_gets_no_error(tiny_dataset):
    # `true` reads nothing and is gone long before inspect writes: its write meets a closed pipe
    command = f"{sys.executable} -m lit_attention inspect {tiny_dataset} | true"
    result = subprocess.run(["bash", "-o", "pipefail", "-c", command], capture_output=True,
                            text=True, cwd=ROOT)  # fmt: skip
    assert result.stderr == "" and result.returncode == 0


REFUSAL_BUDGET = 1.5
"""A refusal may take at most this many times the good path of ``inspect`` (about half a
second): bad input is answered before the training stack is imported."""


def _seconds(args: list[str]) -> tuple[float, subprocess.CompletedProcess]:
    import time

    best, result = float("inf"), None
    for _ in range(2):  # the faster of two: a busy machine slows one, not the ratio
        start = time.perf_counter()
        result = subprocess.run([sys.executable, "-m", "lit_attention", *args],
                                capture_output=True, text=True, timeout=120)  # fmt: skip
        best = min(best, time.perf_counter() - start)
    return best, result


def test_refusals_answer_at_once(tiny_dataset, tmp_path):
    good, result = _seconds(["inspect", str(tiny_dataset), "--no-verify"])
    assert result.returncode == 0
    refusals = [
        ["generate", "--expert-noise", "-1", "--out", str(tmp_path / "x")],
        ["evaluate", "--ckpt", str(tmp_path / "missing.ckpt"), "--out", str(tmp_path / "r.json")],
        ["evaluate", "--ckpt", __file__, "--data", str(tmp_path / "nowhere"),
         "--out", str(tmp_path / "r.json")],
        ["inspect", str(tmp_path / "nowhere")],
    ]  # fmt: skip
    for args in refusals:
        seconds, result = _seconds(args)
        assert result.returncode == 2 and result.stderr.startswith("error: "), args
        assert seconds <= REFUSAL_BUDGET * good, f"{args[0]} took {seconds:.2f} s ({good:.2f})"


def test_generate_refuses_fewer_demonstrations_than_fit_needs(tmp_path):
    out = tmp_path / "few"
    _, result = _seconds(["generate", "--demos", "4", "--out", str(out)])
    assert result.returncode == 2 and not out.exists()
    assert result.stderr.strip() == (
        "error: --demos 4 is too few to train on: a dataset is split 80/10/10 by "
        "demonstrations, so at least 8 are needed"
    )


def test_configs_are_named_from_any_directory(tiny_dataset, tmp_path, monkeypatch):
    from lit_attention.runs.configs import shipped_config, with_shipped_configs

    monkeypatch.chdir(tmp_path)  # outside the checkout
    coord = str(ROOT / "configs" / "attention_coord_32x24.yaml")
    for given in ("attention_coord_32x24", "attention_coord_32x24.yaml",
                  "configs/attention_coord_32x24.yaml"):  # fmt: skip
        assert shipped_config(given) == coord
    assert shipped_config("meta/dsae") == str(ROOT / "configs" / "meta" / "dsae.yaml")
    (tmp_path / "mine.yaml").write_text("{}")
    assert with_shipped_configs(["fit", "--config", "mine.yaml", "--config=quickstart"]) == [
        "fit", "--config", "mine.yaml", f"--config={ROOT / 'configs' / 'quickstart.yaml'}"
    ]  # fmt: skip
    args = ["fit", "--config", "configs/attention_coord_32x24.yaml", *tiny_config_args(
        tiny_dataset, tmp_path), "--trainer.fast_dev_run", "1"]  # fmt: skip
    assert main(args) == 0


def tiny_config_args(dataset, tmp_path) -> list[str]:
    """The tiny override alone (the model config is named by the test)."""
    return tiny_config(ROOT / "configs" / "attention_coord_32x24.yaml", dataset, tmp_path)[2:]


@pytest.mark.slow
def test_the_wheel_ships_the_configs_and_finds_them_by_name(tmp_path):
    import importlib.util
    import zipfile

    import setuptools

    built_in = tuple(int(p) for p in setuptools.__version__.split(".")[:2]) >= (70, 1)
    if not built_in and importlib.util.find_spec("wheel") is None:  # no offline wheel build
        pytest.skip(f"setuptools {setuptools.__version__} needs the wheel package to build")

    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(wheels), str(ROOT)], check=True, capture_output=True,
    )  # fmt: skip
    site = tmp_path / "site"
    with zipfile.ZipFile(next(wheels.glob("*.whl"))) as wheel:
        wheel.extractall(site)  # what pip install puts in site-packages
    names = "from lit_attention.runs.configs import shipped_config as s; " \
        "print(s('attention_coord_32x24')); print(s('plans/thesis.yaml'))"  # fmt: skip
    found = subprocess.run(
        [sys.executable, "-c", names], cwd=tmp_path, env={"PYTHONPATH": str(site)},
        capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    assert found == [str(site / "configs" / "attention_coord_32x24.yaml"),
                     str(site / "configs" / "plans" / "thesis.yaml")]  # fmt: skip
