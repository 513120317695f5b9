"""The HDF5-free dataset cache: NumPy arrays, a JSON manifest, atomic writes, a validating reader.

A dataset is a directory::

    manifest.json           format version, generator parameters, seeds, resolution,
                            camera intrinsics, renderer, counts, per-array shape/dtype/sha256,
                            the sha256 of the two episode files
    images.npy ...          one .npy file per per-sample array (memory-mappable)
    demos.json              the episode spec of every demonstration (start offset, distractors)
    test_trajectories.json  the held-out test episodes, replayed exactly by every method

Everything is written inside ``NAME.partial/`` and renamed into place only when complete.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lit_attention import keys
from lit_attention.common.hashing import sha256_file
from lit_attention.sim.camera_robot import CameraIntrinsics
from lit_attention.sim.scenes import EpisodeSpec
from lit_attention.sim.task import Task
from lit_attention.sim.textures import TEXTURES

FORMAT_VERSION = 2
"""2: the multi-scale target textures and detailed table tops (every window informative)."""
MANIFEST = "manifest.json"
DEMOS = "demos.json"
TEST_TRAJECTORIES = "test_trajectories.json"
ARRAY_FILES: dict[str, str] = {
    keys.IMAGE: "images.npy",
    keys.ACTION: "actions.npy",
    keys.DEMO_INDEX: "demo_index.npy",
    keys.STEP_INDEX: "step_index.npy",
    keys.IS_BACKTRACK: "is_backtrack.npy",
    keys.RELATIVE_POSE: "relative_pose.npy",
    keys.TARGET_PIXEL: "target_pixel.npy",
    keys.CAMERA_POSE: "camera_pose.npy",
}


AGGREGATION = "aggregation"
"""The manifest section of a dataset version with added training demonstrations."""
NEWER_GENERATOR_OPTIONS = {
    "expert_noise": 0.0,
    "task_kind": "reaching",
    "target_placement": "fixed",
    "textures": TEXTURES[0],
}
"""Generator options added after the format was fixed, with the value every older cache of
the format has (it was generated before the option existed)."""


class DatasetError(ValueError):
    """A dataset cache is missing, damaged or does not match what was asked for."""


def with_render_defaults(settings: dict) -> dict:
    """Render settings (a dataset's, or those a checkpoint recorded) with what was recorded
    only later filled in as it was before: the textures, detailed."""
    renderer = {"textures": NEWER_GENERATOR_OPTIONS["textures"], **settings.get("renderer", {})}
    return {**settings, "renderer": renderer}


def partial_path(root: Path) -> Path:
    """Where an unfinished dataset for ``root`` is built."""
    return root.with_name(root.name + ".partial")


# --- writing ------------------------------------------------------------------------------
def write_arrays(directory: Path, arrays: dict[str, np.ndarray]) -> dict[str, dict]:
    """Save every per-sample array as ``.npy``; returns their manifest entries."""
    missing = set(ARRAY_FILES) - set(arrays)
    if missing:
        raise ValueError(f"missing arrays {sorted(missing)}")
    entries = {}
    for key, filename in ARRAY_FILES.items():
        array = np.ascontiguousarray(arrays[key])
        path = directory / filename
        tmp = path.with_name(f".{filename}.tmp")
        with open(tmp, "wb") as handle:
            np.save(handle, array, allow_pickle=False)
        os.replace(tmp, path)
        entries[key] = {
            "file": filename,
            "shape": list(array.shape),
            "dtype": array.dtype.str,
            "sha256": sha256_file(path),
        }
    return entries


def spec_checksums(directory: Path) -> dict[str, str]:
    """The manifest's ``specs`` entry: the sha256 of the two episode files written in
    ``directory`` (the test trajectories every method is scored on must not change unseen)."""
    return {name: sha256_file(directory / name) for name in (DEMOS, TEST_TRAJECTORIES)}


def publish(partial: Path, root: Path) -> None:
    """Move a finished ``partial`` directory to ``root``, replacing an old dataset only now.
    A ``partial`` already gone with ``root`` there was published by a second process that
    generated the same dataset at the same time (two workers of a grid, say): nothing to do,
    and the dataset is not moved aside for nothing."""
    if not partial.is_dir() and root.is_dir():
        return
    if root.exists():
        old = root.with_name(root.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        os.replace(root, old)
        os.replace(partial, root)
        shutil.rmtree(old)
    else:
        os.replace(partial, root)


# --- reading ------------------------------------------------------------------------------
@dataclass
class Dataset:
    """A validated dataset cache; ``arrays`` are memory-mapped, read-only."""

    root: Path
    manifest: dict[str, Any]
    arrays: dict[str, np.ndarray]
    demos: list[EpisodeSpec]
    test_trajectories: list[EpisodeSpec]

    def __len__(self) -> int:
        return int(self.manifest["counts"]["samples"])

    @property
    def num_demos(self) -> int:
        return int(self.manifest["counts"]["demos"])

    @property
    def base_demos(self) -> int:
        """The demonstrations the dataset was generated with. Any after them were added to
        its training block (DAgger), and the 80/10/10 split is cut from these alone."""
        return int(self.manifest.get(AGGREGATION, {}).get("base_demos", self.num_demos))

    @property
    def scene(self) -> str:
        return str(self.manifest["generator"]["scene"])

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` of the stored images."""
        camera = self.manifest["camera"]
        return int(camera["width"]), int(camera["height"])

    @property
    def supersample(self) -> int:
        """Render oversampling factor of the images (rollouts must render the same way)."""
        return int(self.manifest["renderer"]["supersample"])

    @property
    def render_settings(self) -> dict:
        """Everything that decides how a frame looks: camera intrinsics and renderer (with
        the scene's textures)."""
        return with_render_defaults(
            {"camera": self.manifest["camera"], "renderer": self.manifest["renderer"]}
        )

    @property
    def task(self) -> Task:
        """The task the frames were rendered for (written since the manifest had ``task``;
        older caches get the default episode length and success rule)."""
        if "task" in self.manifest:
            return Task.from_dict(self.manifest["task"])
        return Task(self.scene, CameraIntrinsics(**self.manifest["camera"]), self.supersample)

    def target_points(self) -> np.ndarray:
        """The expert's goal for each sample, float64 ``(N, 3)`` (it moves between
        demonstrations only with random target placement)."""
        return self.task.target_points(self.demos, self.arrays[keys.DEMO_INDEX])

    def demo_slices(self) -> list[slice]:
        """Sample ranges of each demonstration (samples are stored demo by demo)."""
        demo_index = np.asarray(self.arrays[keys.DEMO_INDEX])
        bounds = np.flatnonzero(np.diff(demo_index)) + 1
        starts = np.concatenate([[0], bounds])
        ends = np.concatenate([bounds, [len(demo_index)]])
        return [slice(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def _regenerate_hint(root: Path) -> str:
    return f"regenerate it with `lit-attention generate ... --out {root} --overwrite`"


_GENERATE_OPTIONS = {  # manifest generator key: generate option
    "task_kind": "task", "scene": "scene", "distractors": "distractors", "demos": "demos",
    "test_trajectories": "test-trajectories", "seed": "seed", "test_seed": "test-seed",
    "width": "width", "height": "height", "supersample": "supersample",
    "expert_noise": "expert-noise", "target_placement": "target-placement",
    "textures": "textures",
}  # fmt: skip


def generate_command(generator: dict, root: Path) -> str:
    """The ``lit-attention generate`` command that rebuilds a dataset from its manifest."""
    options = [
        f"--{option} {generator[key]}" for key, option in _GENERATE_OPTIONS.items()
        if key in generator and NEWER_GENERATOR_OPTIONS.get(key) != generator[key]  # defaults
    ]  # fmt: skip
    return " ".join(["lit-attention generate", *options, f"--out {root} --overwrite"])


def open_dataset(root: str | Path, verify: bool = True) -> Dataset:
    """Open and validate a dataset cache; raises :class:`DatasetError` saying what is wrong.

    ``verify`` recomputes every array's sha256 against the manifest (about a second for a
    5,000-image dataset); shapes and dtypes are always checked.
    """
    root = Path(root)
    hint = _regenerate_hint(root)
    if not root.is_dir():
        if partial_path(root).is_dir():
            raise DatasetError(
                f"dataset {root} is unfinished ({partial_path(root)} exists); "
                "finish it with `lit-attention generate ... --resume`"
            )
        raise DatasetError(f"no dataset at {root}; create it with `lit-attention generate`")
    try:
        manifest = json.loads((root / MANIFEST).read_text())
    except FileNotFoundError:
        raise DatasetError(f"{root} has no {MANIFEST}; {hint}") from None
    except json.JSONDecodeError as error:
        raise DatasetError(f"{root / MANIFEST} is not valid JSON ({error}); {hint}") from None
    if manifest.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{root} has format version {manifest.get('format_version')!r}, this version of "
            f"lit-attention reads {FORMAT_VERSION} (the scenes changed); regenerate it with "
            f"`{generate_command(manifest.get('generator', {}), root)}`"
        )
    for key, value in NEWER_GENERATOR_OPTIONS.items():
        manifest.setdefault("generator", {}).setdefault(key, value)
    arrays = {key: _open_array(root, key, manifest, verify, hint) for key in ARRAY_FILES}
    lengths = {len(array) for array in arrays.values()}
    if lengths != {manifest["counts"]["samples"]}:
        raise DatasetError(f"{root} arrays disagree on the number of samples {lengths}; {hint}")
    demos = _read_specs(root / DEMOS, hint)
    tests = _read_specs(root / TEST_TRAJECTORIES, hint)
    _check_specs(root, manifest, {DEMOS: demos, TEST_TRAJECTORIES: tests}, verify, hint)
    return Dataset(root, manifest, arrays, demos, tests)


def check_episode_files(dataset: Dataset) -> None:
    """Refuse a dataset whose episode files no longer match its manifest, whatever ``verify``
    it was opened with: a version built from it would record edited files as genuine."""
    specs = {DEMOS: dataset.demos, TEST_TRAJECTORIES: dataset.test_trajectories}
    _check_specs(dataset.root, dataset.manifest, specs, True, _regenerate_hint(dataset.root))


def _check_specs(root: Path, manifest: dict, specs: dict[str, list], verify: bool, hint: str):
    """The episode files hold as many episodes as the manifest counts and, with ``verify``,
    match their checksums (a dataset generated before they were recorded has none)."""
    counts = {DEMOS: manifest["counts"]["demos"],
              TEST_TRAJECTORIES: manifest["counts"]["test_trajectories"]}  # fmt: skip
    for name, episodes in specs.items():
        if len(episodes) != counts[name]:
            raise DatasetError(f"{root / name} holds {len(episodes)} episodes, the manifest "
                               f"counts {counts[name]}; {hint}")  # fmt: skip
        expected = manifest.get("specs", {}).get(name)
        if verify and expected is not None and sha256_file(root / name) != expected:
            raise DatasetError(f"{root / name} does not match its checksum in the manifest; {hint}")


def _open_array(root: Path, key: str, manifest: dict, verify: bool, hint: str) -> np.ndarray:
    entry = manifest.get("arrays", {}).get(key)
    if entry is None:
        raise DatasetError(f"{root / MANIFEST} does not list array {key!r}; {hint}")
    path = root / entry["file"]
    if not path.is_file():
        raise DatasetError(f"{path} is missing; {hint}")
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError) as error:
        raise DatasetError(f"{path} is damaged or truncated ({error}); {hint}") from None
    if list(array.shape) != entry["shape"] or array.dtype.str != entry["dtype"]:
        raise DatasetError(
            f"{path} has shape {list(array.shape)} {array.dtype.str}, the manifest says "
            f"{entry['shape']} {entry['dtype']}; {hint}"
        )
    if verify and sha256_file(path) != entry["sha256"]:
        raise DatasetError(f"{path} does not match its checksum in the manifest; {hint}")
    return array


def _read_specs(path: Path, hint: str) -> list[EpisodeSpec]:
    try:
        return [EpisodeSpec.from_dict(item) for item in json.loads(path.read_text())]
    except FileNotFoundError:
        raise DatasetError(f"{path} is missing; {hint}") from None
    except (json.JSONDecodeError, KeyError, TypeError) as error:
        raise DatasetError(f"{path} is damaged ({error}); {hint}") from None
