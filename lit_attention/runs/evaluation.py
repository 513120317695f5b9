"""Closed-loop evaluation of a checkpoint: what ``lit-attention evaluate`` and the test after
``fit`` run. The checkpoint is read once, safely; its policy runs the dataset's test
trajectories (or fresh ones) and the result is written atomically as ``result.json``."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from callbacks.clock import DEVICE_KEY, PRECISION_KEY, FitClock
from callbacks.clock import STATE_KEY as CLOCK_KEY
from lit_attention import keys
from lit_attention.common.checkpoints import SUMMARY_KEY, read_checkpoint
from lit_attention.data.cache import Dataset, open_dataset
from lit_attention.data.writing import atomic_write_bytes, atomic_write_json, write_png
from lit_attention.eval.episodes import (
    VALIDATION_SEED,
    check_render_settings,
    check_seed_apart,
    check_task,
    test_episodes,
)
from lit_attention.eval.metrics import summarise_task
from lit_attention.eval.progress import StartBar, episode_bar
from lit_attention.eval.relabel import VALIDATION_EPISODES
from lit_attention.eval.rollout import RolloutRunner, evaluate_policy
from lit_attention.eval.visualise import filmstrip, gif_bytes, policy_frames
from lit_attention.models.base import policy_from_checkpoint, stored_policy_class

RESULT = "result.json"
if TYPE_CHECKING:
    from lit_attention.sim.perturb import Perturbation

INFERENCE_CALLS = 20  # timed act() calls behind result.json's inference_ms
OBSERVED = (keys.IMAGE, keys.TARGET_PIXEL, keys.RELATIVE_POSE, keys.CAMERA_POSE)
DEFAULT_SETTING = "dataset"


def _datamodule_state(checkpoint: dict) -> dict:
    """What the DataModule filed in the checkpoint (its render settings and task)."""
    return next(
        (v for v in checkpoint.values() if isinstance(v, dict) and "render_settings" in v), {}
    )


def evaluate_checkpoint(
    ckpt: str | Path,
    data: str | Path | None = None,
    trajectories: int | None = None,
    test_distractors: str = DEFAULT_SETTING,
    test_seed: int | None = None,
    workers: int = 1,
    steps: int | None = None,
    out: str | Path | None = RESULT,
    progress: StartBar | None = None,
    films: int = 0,
    perturbation: Perturbation | None = None,
    grounding: bool = True,
) -> dict:
    """Closed-loop evaluation of a checkpoint on its dataset's test trajectories (or fresh
    ones from ``test_seed``); writes (to ``out``, unless ``None``) and returns the
    ``result.json`` payload. The checkpoint
    is read once, safely; a dataset rendered unlike the training frames is refused. With
    ``films`` the first that many episodes are also recorded (:func:`write_films`);
    ``progress(count)`` starts a bar once the inputs are checked. ``perturbation`` runs the
    same episodes changed the evaluation-only way it names (:mod:`lit_attention.sim.perturb`;
    the result records it); ``grounding`` records where the policy looked at every step."""
    if films < 0:
        raise ValueError(f"films must be >= 0, got {films}")
    checkpoint = read_checkpoint(ckpt, option="--ckpt")
    policy = policy_from_checkpoint(checkpoint)
    root = data or checkpoint.get("datamodule_hyper_parameters", {}).get("root")
    if root is None:
        raise ValueError(f"{ckpt} does not name its dataset; pass --data DIR")
    dataset = open_dataset(root)
    check_task(_datamodule_state(checkpoint).get("task"), dataset)
    check_render_settings(_datamodule_state(checkpoint).get("render_settings"), dataset)
    task = dataset.task.with_steps(steps)
    if test_seed is not None:
        _check_seed_apart_from_training(checkpoint, root, test_seed)
    episodes = test_episodes(dataset, trajectories, test_distractors, test_seed)
    advance = progress(len(episodes)) if progress else None
    results = evaluate_policy(
        policy, task, episodes, workers, advance, perturbation=perturbation, grounding=grounding
    )
    summary = summarise_task(results, task)
    if perturbation is not None:
        summary["perturbation"] = {**asdict(perturbation), "description": perturbation.describe()}
    summary.update(
        checkpoint=str(ckpt), data=str(root), steps=task.episode_steps,
        test_distractors=test_distractors, test_seed=test_seed,
        policy=stored_policy_class(checkpoint), task=task.to_dict(),
        tested_on=tested_on(dataset), training=_training(checkpoint, dataset, ckpt),
        parameters=_parameters(policy),
        inference_ms=_inference_ms(policy, dataset), training_seconds=_training_seconds(checkpoint),
    )  # fmt: skip
    if out is not None:  # None: a fit without a run folder, which writes nothing
        atomic_write_json(Path(out), summary)
        write_films(policy, task, episodes[:films], Path(out))
    return summary


def evaluate_on_validation(
    ckpt: str | Path,
    data: str | Path,
    episodes: int = VALIDATION_EPISODES,
    workers: int = 1,
    out: str | Path | None = None,
) -> dict:
    """A checkpoint on ``episodes`` validation episodes (seed 7, never a test trajectory):
    what DAgger's rounds and the plan's choices between runs (a family's DART level) are
    judged on. The same episodes as the rollout callback's, through :func:`evaluate_checkpoint`
    (``out``: where its ``result.json`` payload goes; ``None`` writes nothing). A choice needs
    no grounding, so it is not measured here."""
    check_seed_apart(open_dataset(data, verify=False), VALIDATION_SEED, "validation")
    return evaluate_checkpoint(
        ckpt, data=data, trajectories=episodes, test_seed=VALIDATION_SEED, workers=workers,
        out=out, progress=episode_bar("validation episodes", leave=False), grounding=False,
    )  # fmt: skip


def tested_on(dataset: Dataset) -> dict:
    """The evaluated dataset as the reports tell tests apart: its generator options (scene,
    distractors, task) and its task's episode length, which ``--steps`` may have changed."""
    return {"generator": dataset.manifest["generator"], "episode_steps": dataset.task.episode_steps}


def _check_seed_apart_from_training(checkpoint: dict, root: str | Path, test_seed: int) -> None:
    """Fresh test episodes on another dataset than the policy's own (``--data``) must not be
    its training episodes either: a DAgger round's policy trained on its rounds' seeds."""
    trained = checkpoint.get("datamodule_hyper_parameters", {}).get("root")
    if trained and Path(trained).is_dir() and Path(trained).resolve() != Path(root).resolve():
        check_seed_apart(open_dataset(trained, verify=False), test_seed, "test", ("seed",))


def checkpoint_figures(checkpoint: dict) -> dict[str, float]:
    """The validation figures a checkpoint recorded at its epoch (its model's summary, and the
    score of the checkpoint callbacks that monitored one)."""
    figures = {name: float(value) for name, value in checkpoint.get(SUMMARY_KEY, {}).items()}
    for name, state in checkpoint.get("callbacks", {}).items():
        if name.startswith("ModelCheckpoint") and state.get("monitor"):
            figures.setdefault(state["monitor"], float(state["best_model_score"]))
    return figures


def checkpoint_result(ckpt: str | Path, out: Path | None) -> dict:
    """The ``result.json`` of a run that has no closed-loop evaluation (a DSAE): the
    validation figures its best checkpoint recorded, what it was trained on and how long it
    trained; written atomically to ``out`` unless that is ``None``."""
    checkpoint = read_checkpoint(ckpt)
    summary = {
        "checkpoint": str(ckpt),
        "data": checkpoint.get("datamodule_hyper_parameters", {}).get("root"),
        "figures": checkpoint_figures(checkpoint),
        "training": _training(checkpoint, ckpt=ckpt),
        "training_seconds": _training_seconds(checkpoint),
    }
    if out is not None:
        atomic_write_json(out, summary)
    return summary


def _training(
    checkpoint: dict, evaluated: Dataset | None = None, ckpt: str | Path | None = None
) -> dict | None:
    """What the model was trained on, for the reports: its dataset's generator options,
    training fraction and the figure its checkpoint ``ckpt`` was kept on (``None`` when the
    training dataset is not here to ask)."""
    hparams = checkpoint.get("datamodule_hyper_parameters", {})
    root = hparams.get("root")
    if root is None:
        return None
    try:
        same = evaluated is not None and Path(root).resolve() == evaluated.root.resolve()
        dataset = evaluated if same else open_dataset(root, verify=False)
    except (ValueError, OSError):
        return None
    return {
        "data": str(root),
        "train_fraction": hparams.get("train_fraction"),
        "generator": dataset.manifest["generator"],
        "kept_on": None if ckpt is None else kept_on(checkpoint, ckpt),
        "device": _fit_clock(checkpoint).get(DEVICE_KEY),  # None: trained before it was kept
        "precision": _fit_clock(checkpoint).get(PRECISION_KEY),
    }


def kept_on(checkpoint: dict, ckpt: str | Path) -> str | None:
    """The figure whose best value chose this checkpoint file (``val/loss``, or a closed-loop
    one such as ``val_rollout/success_rate``); ``None`` for one no monitor chose (``last``)."""
    for name, state in checkpoint.get("callbacks", {}).items():
        if not (name.startswith("ModelCheckpoint") and isinstance(state, dict)):
            continue
        if (
            state.get("monitor")
            and Path(state.get("best_model_path") or "").name == Path(ckpt).name
        ):
            return str(state["monitor"])
    return None


def _parameters(policy) -> int:
    """Every parameter the policy holds, frozen parts (a DSAE, an agent) included."""
    return int(sum(p.numel() for p in policy.parameters()))


def _inference_ms(policy, dataset: Dataset, calls: int = INFERENCE_CALLS) -> float:
    """The median milliseconds of one ``act`` on a stored frame, in this process (the network
    and its preprocessing, no rendering)."""
    observation = {key: np.asarray(dataset.arrays[key][0]) for key in OBSERVED}
    policy.reset()
    for _ in range(3):  # warm-up: first calls allocate
        policy.act(observation)
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        policy.act(observation)
        times.append(time.perf_counter() - start)
    policy.reset()
    return 1000 * float(np.median(times))


def _fit_clock(checkpoint: dict) -> dict:
    """The checkpoint's fit clock state (empty for a checkpoint written without one)."""
    state = checkpoint.get("callbacks", {})
    return next((v for k, v in state.items() if k.split("{")[0] == FitClock.__qualname__), {})


def _training_seconds(checkpoint: dict) -> float | None:
    """How long the run had trained when it wrote this checkpoint (its fit clock); ``None``
    for a checkpoint written without one."""
    clock = _fit_clock(checkpoint)
    return float(clock[CLOCK_KEY]) if CLOCK_KEY in clock else None


def write_films(policy, task, episodes: Sequence, out: Path) -> None:
    """Record each episode again, inline, and write it next to ``out`` as an animation
    (``OUT-STEM_film_NN.gif``) and an 8-frame filmstrip (``.png``), with the target marked
    and the policy's window or attention drawn."""
    with RolloutRunner(task) as runner:
        for index, spec in enumerate(episodes):
            result, observations = runner.record(policy, spec)
            frames = policy_frames(policy, observations, result.distances)
            stem = out.with_name(f"{out.stem}_film_{index:02d}")
            atomic_write_bytes(stem.with_suffix(".gif"), gif_bytes(frames))
            write_png(stem.with_suffix(".png"), filmstrip(frames))
