"""Generate a demonstration dataset: resumable, parallel, byte-reproducible.

Every demonstration ``i`` draws its randomness from ``SeedSequence(seed, spawn_key=(i,))`` and
is written as its own shard (``NAME.partial/shards/demo_00042.npz``, atomically), so the result
does not depend on the number of workers or on interruptions: a resumed run skips the shards
that exist and ends byte-identical to an uninterrupted one. Test trajectories come from their
own seed the same way. The DART noise of demonstration ``i`` (``expert_noise``) comes from a
stream of its own, ``SeedSequence(seed, spawn_key=(i, NOISE_STREAM))``, so the start offsets,
distractors and pushes are the same at every noise level, and noise 0 draws nothing.
"""

from __future__ import annotations

import json
import multiprocessing
import shutil
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path

import numpy as np

from lit_attention import __version__, keys
from lit_attention.data.cache import (
    ARRAY_FILES,
    DEMOS,
    FORMAT_VERSION,
    MANIFEST,
    TEST_TRAJECTORIES,
    DatasetError,
    partial_path,
    publish,
    spec_checksums,
    write_arrays,
)
from lit_attention.data.config import GENERATION_DEFAULTS, GenerationConfig
from lit_attention.data.writing import atomic_save_npz, atomic_write_json, unwritable_ancestor
from lit_attention.sim.bullet import RENDERER
from lit_attention.sim.layout import episode_rng
from lit_attention.sim.scenes import EpisodeSpec
from lit_attention.sim.task import (
    make_env,
)

PARAMS = "params.json"
SHARDS = "shards"
NOISE_STREAM = 1  # the spawn-key stream of a demonstration's DART noise


def demo_spec(config: GenerationConfig, index: int) -> tuple[EpisodeSpec, np.random.Generator]:
    """Episode spec of demonstration ``index`` (the first has no start offset) and the rest of
    its random stream (used for the backtrack push)."""
    rng = episode_rng(config.seed, index)
    spec = config.task.sample_episode(config.distractors, rng, zero_offset=index == 0)
    return spec, rng


def test_trajectories(config: GenerationConfig) -> list[EpisodeSpec]:
    """The dataset's held-out test episodes, drawn from ``test_seed``."""
    task = config.task
    return [
        task.sample_episode(config.distractors, episode_rng(config.test_seed, j))
        for j in range(config.test_trajectories)
    ]


# --- worker side --------------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(config: GenerationConfig, shard_dir: str) -> None:
    _WORKER["config"] = config
    _WORKER["shard_dir"] = Path(shard_dir)
    _WORKER["env"] = make_env(config.task)


def _shard_path(shard_dir: Path, index: int) -> Path:
    return shard_dir / f"demo_{index:05d}.npz"


def _generate_demo(index: int) -> tuple[int, int]:
    config: GenerationConfig = _WORKER["config"]
    spec, rng = demo_spec(config, index)
    noise_rng = episode_rng(config.seed, index, NOISE_STREAM)
    demo = config.task.demonstrate(_WORKER["env"], spec, rng, config.expert_noise, noise_rng)
    arrays = demo.arrays()
    arrays["steps_to_arrival"] = np.int32(demo.steps_to_arrival)
    atomic_save_npz(_shard_path(_WORKER["shard_dir"], index), arrays)
    return index, len(demo.samples)


def _run_inline(config: GenerationConfig, shard_dir: Path, pending: list[int]) -> Iterator:
    _init_worker(config, str(shard_dir))
    try:
        yield from map(_generate_demo, pending)
    finally:
        _WORKER.pop("env").close()


def _run_pool(config: GenerationConfig, shard_dir: Path, pending: list[int], workers: int):
    context = multiprocessing.get_context("spawn")  # pybullet clients must not be forked
    with context.Pool(workers, _init_worker, (config, str(shard_dir))) as pool:
        yield from pool.imap_unordered(_generate_demo, pending)


# --- driver -------------------------------------------------------------------------------
def _check_destination(root: Path, overwrite: bool, resume: bool) -> Path:
    partial = partial_path(root)
    if overwrite and resume:
        raise ValueError("--overwrite and --resume exclude each other; pass one of them")
    if root.exists() and not root.is_dir():
        raise ValueError(f"--out {root} exists and is not a directory")
    if root.exists() and not (overwrite or resume):
        raise ValueError(f"dataset {root} already exists; pass --overwrite to replace it")
    if partial.exists() and not (overwrite or resume):
        raise ValueError(
            f"an interrupted generation exists at {partial}; pass --resume to continue it "
            "or --overwrite to start again"
        )
    if (probe := unwritable_ancestor(root.resolve())) is not None:
        raise ValueError(f"--out {root} is not writable (no write permission in {probe})")
    return partial


FRAMES_PER_DEMO = 35  # a reaching demonstration with its backtrack frames (5,250 / 150)
SECONDS_PER_FRAME = 0.008  # TinyRenderer at 128x96 on one core, the expert's step included


class GenerationInterrupted(KeyboardInterrupt):
    """Ctrl-C while a fit generated its dataset: the message says how to resume it."""


def generation_notice(config: GenerationConfig, out: Path, workers: int) -> str:
    """What generating ``out`` will make and roughly cost, said before it starts (a typo in a
    dataset path would otherwise start a long generation unannounced)."""
    frames = config.demos * FRAMES_PER_DEMO
    megabytes = frames * config.width * config.height * 3 / 1e6
    seconds = frames * SECONDS_PER_FRAME * config.supersample**2 / max(1, workers)
    what = f"{config.task_kind} {config.scene}, {config.distractors} distractors"
    return (f"no dataset at {out}: generating {config.demos} demonstrations ({what}) there, "
            f"about {megabytes:.0f} MB and {seconds:.0f} s with {workers} worker(s); Ctrl-C "
            "stops it, and the same command resumes it")  # fmt: skip


def generate_dataset(
    config: GenerationConfig,
    out: str | Path,
    workers: int = 1,
    overwrite: bool = False,
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Generate (or finish) the dataset ``out``; returns its path.

    ``progress(done, total)`` is called after every demonstration. With ``resume`` an
    existing complete dataset with the same parameters is left as it is.
    """
    config.validate()
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    root = Path(out)
    partial = _check_destination(root, overwrite, resume)
    if resume and root.is_dir() and not partial.exists():
        _check_same_params(json.loads((root / MANIFEST).read_text())["generator"], config, root)
        return root
    if overwrite and partial.exists():
        shutil.rmtree(partial)
    shard_dir = partial / SHARDS
    shard_dir.mkdir(parents=True, exist_ok=True)
    params_path = partial / PARAMS
    if params_path.exists():
        stored = json.loads(params_path.read_text())
        _check_same_format(stored.get("format_version"), partial)
        _check_same_params(stored, config, partial)
    else:
        atomic_write_json(params_path, {**asdict(config), "format_version": FORMAT_VERSION})

    if not (partial / MANIFEST).exists():  # a run killed after finalising only publishes
        _generate_shards(config, shard_dir, workers, progress)
        _finalise(config, partial)
    publish(partial, root)
    shutil.rmtree(root / SHARDS, ignore_errors=True)
    (root / PARAMS).unlink(missing_ok=True)
    return root


def _generate_shards(
    config: GenerationConfig,
    shard_dir: Path,
    workers: int,
    progress: Callable[[int, int], None] | None,
) -> None:
    pending = [i for i in range(config.demos) if not _shard_path(shard_dir, i).exists()]
    done = config.demos - len(pending)
    if progress:
        progress(done, config.demos)
    if not pending:
        return
    if workers == 1:
        runner = _run_inline(config, shard_dir, pending)
    else:
        runner = _run_pool(config, shard_dir, pending, min(workers, len(pending)))
    for _ in runner:
        done += 1
        if progress:
            progress(done, config.demos)


def _check_same_format(stored: int | None, where: Path) -> None:
    """Shards rendered by another format version (older scenes) must not be finished with
    this one's: the dataset would mix the two under the newer number."""
    if stored != FORMAT_VERSION:
        started = "recorded no dataset format" if stored is None else f"wrote format {stored}"
        raise ValueError(
            f"{where} was started by a lit-attention that {started}, this one writes format "
            f"{FORMAT_VERSION}; delete it or pass --overwrite to start again"
        )


def _check_same_params(stored: dict, config: GenerationConfig, where: Path) -> None:
    wanted, defaults = asdict(config), asdict(GENERATION_DEFAULTS)
    # a key newer than the stored parameters had its default value then
    differing = [
        f"{k}={stored.get(k, defaults[k])!r} (asked {v!r})"
        for k, v in wanted.items()
        if stored.get(k, defaults[k]) != v
    ]
    if differing:
        raise ValueError(
            f"{where} was generated with other parameters: {', '.join(differing)}; "
            "pass --overwrite to start again"
        )


def _finalise(config: GenerationConfig, partial: Path) -> None:
    """Concatenate the shards into the cache arrays and write the manifest last."""
    shard_dir = partial / SHARDS
    parts: dict[str, list[np.ndarray]] = {key: [] for key in ARRAY_FILES}
    steps_to_arrival = []
    for index in range(config.demos):
        try:
            with np.load(_shard_path(shard_dir, index), allow_pickle=False) as shard:
                for key in ARRAY_FILES:
                    if key != keys.DEMO_INDEX:
                        parts[key].append(shard[key])
                count = len(shard[keys.ACTION])
                steps_to_arrival.append(int(shard["steps_to_arrival"]))
        except (OSError, ValueError, KeyError) as error:
            raise DatasetError(
                f"shard {index} in {shard_dir} is damaged ({error}); delete it and --resume"
            ) from None
        parts[keys.DEMO_INDEX].append(np.full(count, index, dtype=np.int32))
    arrays = {key: np.concatenate(chunks) for key, chunks in parts.items()}
    entries = write_arrays(partial, arrays)
    demos = [demo_spec(config, i)[0].to_dict() for i in range(config.demos)]
    atomic_write_json(partial / DEMOS, demos)
    atomic_write_json(partial / TEST_TRAJECTORIES, [t.to_dict() for t in test_trajectories(config)])
    manifest = {
        "format_version": FORMAT_VERSION,
        "lit_attention_version": __version__,
        "generator": asdict(config),
        "task": config.task.to_dict(),
        "camera": config.intrinsics.to_dict(),
        "renderer": {
            "name": RENDERER,
            "shadows": True,
            "supersample": config.supersample,
            "textures": config.textures,
        },  # fmt: skip
        "counts": {
            "demos": config.demos,
            "samples": int(len(arrays[keys.ACTION])),
            "backtrack_samples": int(arrays[keys.IS_BACKTRACK].sum()),
            "test_trajectories": config.test_trajectories,
            "mean_steps_to_arrival": float(np.mean(steps_to_arrival)),
        },
        "arrays": entries,
        "specs": spec_checksums(partial),
    }
    atomic_write_json(partial / MANIFEST, manifest)  # written last: marks the data complete
