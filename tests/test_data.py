"""Dataset cache: reproducibility, resumption, validation and the generate/inspect commands."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lit_attention import keys
from lit_attention.cli import main
from lit_attention.data.cache import ARRAY_FILES, DatasetError, open_dataset, partial_path
from lit_attention.data.generate import generate_dataset
from lit_attention.data.writing import atomic_save_npz, atomic_write_json

from .conftest import TINY


def _arrays(root: Path) -> dict[str, np.ndarray]:
    dataset = open_dataset(root)
    return {key: np.asarray(array) for key, array in dataset.arrays.items()}


def _file_bytes(root: Path) -> dict[str, bytes]:
    return {name: (root / name).read_bytes() for name in ARRAY_FILES.values()}


def test_dataset_layout_and_contents(tiny_dataset):
    dataset = open_dataset(tiny_dataset)
    manifest = dataset.manifest
    assert manifest["counts"]["demos"] == 10 and len(dataset.test_trajectories) == 3
    assert manifest["renderer"]["name"] == "tiny_renderer" and manifest["renderer"]["shadows"]
    assert manifest["camera"]["width"] == 64 and manifest["camera"]["fov_deg"] == 60.0
    images = dataset.arrays[keys.IMAGE]
    assert images.dtype == np.uint8 and images.shape[1:] == (48, 64, 3)
    assert isinstance(images, np.memmap)
    assert dataset.arrays[keys.ACTION].shape == (len(dataset), 6)
    assert dataset.arrays[keys.RELATIVE_POSE].shape == (len(dataset), 6)
    assert dataset.arrays[keys.TARGET_PIXEL].shape == (len(dataset), 2)
    assert [s.stop - s.start for s in dataset.demo_slices()] == list(
        np.bincount(dataset.arrays[keys.DEMO_INDEX])
    )
    assert len(dataset.test_trajectories[0].distractors) == 3  # full descriptors stored
    assert dataset.demos[0].start_offset == (0.0,) * 6  # the first demo has no offset
    assert not list(tiny_dataset.parent.glob("*.partial"))


def test_same_seed_is_byte_identical_and_independent_of_workers(tmp_path, tiny_dataset):
    again = generate_dataset(TINY, tmp_path / "again", workers=2)
    assert _file_bytes(again) == _file_bytes(tiny_dataset)
    records = ("test_trajectories.json", "demos.json", "manifest.json")
    for name in records:  # every file, not only the arrays
        assert (again / name).read_bytes() == (tiny_dataset / name).read_bytes(), name
    assert {p.name for p in again.iterdir() if p.is_file()} == {*ARRAY_FILES.values(), *records}


def test_a_datamodule_generates_its_missing_dataset_as_generate_would(tmp_path, tiny_dataset):
    from datamodules.demonstrations import DemonstrationDataModule

    root = tmp_path / "first_use"
    datamodule = DemonstrationDataModule(
        root=str(root), scene=TINY.scene, distractors=TINY.distractors, demos=TINY.demos,
        test_trajectories=TINY.test_trajectories, image_width=TINY.width,
        image_height=TINY.height, workers=1,
    )  # fmt: skip
    datamodule.prepare_data()
    assert _file_bytes(root) == _file_bytes(tiny_dataset)  # what `generate` writes
    assert datamodule.open().manifest == open_dataset(tiny_dataset).manifest


def test_a_datamodule_takes_a_task_kinds_own_generation_defaults(tmp_path):
    from datamodules.demonstrations import DemonstrationDataModule
    from lit_attention.data.config import default_demos, default_distractors

    disc = DemonstrationDataModule(root=str(tmp_path / "d"), task_kind="disc-insertion")
    assert (disc.generation.demos, disc.generation.distractors) == (
        default_demos("disc-insertion"), default_distractors("disc-insertion"),
    ) == (39, "none")  # fmt: skip
    assert disc.required == {"task_kind": "disc-insertion"}  # only what was asked is checked


def test_other_seed_differs(tmp_path, tiny_dataset):
    other = generate_dataset(replace(TINY, seed=1), tmp_path / "other")
    assert _file_bytes(other)["images.npy"] != _file_bytes(tiny_dataset)["images.npy"]
    test_seed = generate_dataset(replace(TINY, demos=1, test_seed=7), tmp_path / "tests")
    assert json.loads((test_seed / "test_trajectories.json").read_text()) != json.loads(
        (tiny_dataset / "test_trajectories.json").read_text()
    )


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "lit_attention", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


def _tiny_args(out: Path, demos: int) -> list[str]:
    return [
        "generate", "--scene", "scene1", "--demos", str(demos), "--test-trajectories", "3",
        "--width", "64", "--height", "48", "--out", str(out), "--quiet",
    ]  # fmt: skip


@pytest.mark.slow
def test_interrupted_generation_resumes_identically(tmp_path):
    demos = 16
    reference = generate_dataset(replace(TINY, demos=demos), tmp_path / "reference")
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "lit_attention", *_tiny_args(out, demos)]
    process = subprocess.Popen(command, start_new_session=True)
    shards = partial_path(out) / "shards"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(shards.glob("demo_*.npz"))) < 3:
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert not out.exists(), "the kill came too late to test resumption"
    done = len(list(shards.glob("demo_*.npz")))
    assert 3 <= done < demos

    refused = _cli(*_tiny_args(out, demos))
    assert refused.returncode != 0 and "--resume" in refused.stderr
    resumed = _cli(*_tiny_args(out, demos), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert _file_bytes(out) == _file_bytes(reference)
    assert not partial_path(out).exists()


@pytest.mark.parametrize("started_by", [{"format_version": 1}, {}])
def test_a_generation_started_by_another_format_is_not_finished(tmp_path, started_by):
    from dataclasses import asdict

    config = replace(TINY, demos=2)
    partial = partial_path(tmp_path / "d")
    (partial / "shards").mkdir(parents=True)
    (partial / "params.json").write_text(json.dumps({**asdict(config), **started_by}))
    with pytest.raises(ValueError, match=r"was started by a lit-attention that .*, this one "
                       r"writes format \d+; delete it or pass --overwrite"):  # fmt: skip
        generate_dataset(config, tmp_path / "d", resume=True)
    assert not (tmp_path / "d").exists() and (partial / "params.json").is_file()


def _copy_dataset(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_atomic_writes_give_files_the_mode_open_would(tmp_path):
    umask = os.umask(0o022)
    try:
        atomic_write_json(tmp_path / "result.json", {"success_rate": 0.5})
        atomic_save_npz(tmp_path / "shard.npz", {"x": np.zeros(3)})
    finally:
        os.umask(umask)
    for name in ("result.json", "shard.npz"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name
    assert json.loads((tmp_path / "result.json").read_text()) == {"success_rate": 0.5}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


class _Unsaveable:
    def __array__(self, *args, **kwargs):
        raise ValueError("unserialisable")


def test_a_write_that_fails_midway_leaves_the_old_file_whole(tmp_path):
    atomic_write_json(tmp_path / "result.json", {"success_rate": 0.5})
    before = (tmp_path / "result.json").read_bytes()
    with pytest.raises(ValueError, match="unserialisable"):
        # np.savez writes the first array, then fails on the object array
        atomic_save_npz(tmp_path / "result.json", {"a": np.zeros(1000), "b": _Unsaveable()})
    assert (tmp_path / "result.json").read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]  # no temporary file left


def test_truncated_array_is_refused(tmp_path, tiny_dataset):
    root = _copy_dataset(tiny_dataset, tmp_path / "truncated")
    path = root / "images.npy"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DatasetError, match=r"images.npy is damaged or truncated.*regenerate"):
        open_dataset(root)


def test_edited_array_is_refused(tmp_path, tiny_dataset):
    root = _copy_dataset(tiny_dataset, tmp_path / "edited")
    actions = np.load(root / "actions.npy")
    actions[0, 0] += 1.0
    np.save(root / "actions.npy", actions)
    with pytest.raises(DatasetError, match="actions.npy does not match its checksum"):
        open_dataset(root)


def test_edited_or_cut_episode_files_are_refused(tmp_path, tiny_dataset):
    root = _copy_dataset(tiny_dataset, tmp_path / "episodes")
    tests = json.loads((root / "test_trajectories.json").read_text())
    (root / "test_trajectories.json").write_text(json.dumps(tests[:-1]))  # one test fewer
    with pytest.raises(DatasetError, match=r"test_trajectories.json holds \d+ episodes, the "
                       r"manifest counts \d+; .*regenerate"):  # fmt: skip
        open_dataset(root, verify=False)  # the count is always checked
    tests[0]["start_offset"][0] += 0.1  # as many episodes, one moved
    (root / "test_trajectories.json").write_text(json.dumps(tests))
    with pytest.raises(DatasetError, match="test_trajectories.json does not match its checksum"):
        open_dataset(root)
    demos = json.loads((root / "demos.json").read_text())
    (root / "demos.json").write_text(json.dumps(demos[:-1]))
    with pytest.raises(DatasetError, match="demos.json holds"):
        open_dataset(root, verify=False)


def test_missing_manifest_is_refused(tmp_path, tiny_dataset):
    root = _copy_dataset(tiny_dataset, tmp_path / "nomanifest")
    (root / "manifest.json").unlink()
    with pytest.raises(DatasetError, match="has no manifest.json"):
        open_dataset(root)


def _assert_one_line_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    assert result.returncode != 0
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_bad_inputs_exit_nonzero_with_one_line(tmp_path, tiny_dataset):
    before = _file_bytes(tiny_dataset)
    _assert_one_line_error(
        _cli("generate", "--scene", "scene9", "--out", str(tmp_path / "x")), "scene9", "scene1"
    )
    _assert_one_line_error(
        _cli("generate", "--demos", "0", "--out", str(tmp_path / "x")), "--demos", "0"
    )
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    _assert_one_line_error(
        _cli("generate", "--demos", "8", "--out", str(blocker / "sub")), "not writable"
    )
    _assert_one_line_error(
        _cli("generate", "--demos", "8", "--out", str(tiny_dataset)),
        "already exists",
        "--overwrite",
    )
    _assert_one_line_error(
        _cli("generate", "--distractors", "many", "--out", str(tmp_path / "x")), "many"
    )
    _assert_one_line_error(_cli("inspect", str(tmp_path / "missing")), "no dataset")
    _assert_one_line_error(
        _cli("generate", "--seed", "-1", "--out", str(tmp_path / "x")),
        "argument --seed: seed '-1' must be a whole number >= 0",
    )
    preview = ["--preview", str(tmp_path / "p.png"), "--preview-demos", "0"]
    _assert_one_line_error(_cli("inspect", str(tiny_dataset), *preview), "--preview-demos", "0")
    assert _file_bytes(tiny_dataset) == before
    assert not (tmp_path / "x").exists() and not partial_path(tmp_path / "x").exists()


def test_a_dataset_published_by_a_second_process_is_left_in_place(tmp_path, tiny_dataset):
    """Two processes generating one missing dataset: the later publish finds it published."""
    from lit_attention.data.cache import publish

    root = tmp_path / "copy"
    partial = tmp_path / "copy.partial"
    subprocess.run(["cp", "-r", str(tiny_dataset), str(partial)], check=True)
    publish(partial, root)  # the first process
    publish(partial, root)  # the second: its partial folder went with the first
    assert open_dataset(root).manifest == open_dataset(tiny_dataset).manifest
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy"]


def test_overwrite_replaces_dataset(tmp_path):
    root = generate_dataset(replace(TINY, demos=1), tmp_path / "d")
    generate_dataset(replace(TINY, demos=2), root, overwrite=True)
    assert open_dataset(root).num_demos == 2
    assert not list(tmp_path.glob("d.*"))


def test_inspect_prints_statistics_and_writes_preview(tmp_path, tiny_dataset, capsys):
    preview = tmp_path / "preview.png"
    assert main(["inspect", str(tiny_dataset), "--preview", str(preview), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.split("\npreview written")[0])
    dataset = open_dataset(tiny_dataset)
    actions = np.asarray(dataset.arrays[keys.ACTION], dtype=np.float64)
    assert summary["demos"] == 10 and summary["samples"] == len(dataset) == len(actions)
    assert summary["mean_demo_length"] == pytest.approx(len(dataset) / 10)
    assert list(summary["actions"]) == ["vx", "vy", "vz", "rx", "ry", "rz"]
    for i, stats in enumerate(summary["actions"].values()):  # the array's own statistics
        assert (stats["mean"], stats["max"]) == pytest.approx(
            (actions[:, i].mean(), actions[:, i].max())
        )
    assert summary["lateral_deviation_m"]["p90"] < 1e-3  # clean demonstrations fly straight
    import cv2

    image = cv2.imread(str(preview))
    assert image.shape == (2 * 2 * 48, 4 * 2 * 64, 3)  # 8 demos in two rows of 4, at 2x
