"""Closed-loop rollouts of a policy in the simulator, inline or in a pool of processes.

Only the policy protocol is used (``reset()`` / ``act(obs)``). To reach worker processes a
policy travels as a :class:`PolicySnapshot` (its class path, hyperparameters and weights) and is
rebuilt there on the CPU with one thread, so workers never compete for cores.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from lit_attention.data.cache import Dataset
from lit_attention.data.generate import episode_rng
from lit_attention.eval.metrics import EpisodeResult, episode_result
from lit_attention.policy import Policy, import_class, qualified_name
from lit_attention.sim.camera_robot import CameraIntrinsics
from lit_attention.sim.env import EPISODE_STEPS, ReachingEnv
from lit_attention.sim.scenes import (
    EpisodeSpec,
    add_random_distractors,
    get_scene,
    sample_distractors,
    sample_episode,
)

TEST_DISTRACTORS = ("dataset", "scene", "random")
"""``dataset``: the episodes' own distractors; ``scene``: the scene's fixed distractors placed
afresh; ``random``: the episodes' distractors plus three random ones each."""
_INJECTION_SEED_OFFSET = 1_000_003  # keeps injected distractors independent of the episodes
_EPISODES_PER_TASK = 4


@dataclass(frozen=True)
class RolloutTask:
    """Where episodes run: the scene, camera and renderer of the policy's dataset, so that
    rollouts render exactly as the training frames were rendered."""

    scene: str
    intrinsics: CameraIntrinsics
    steps: int = EPISODE_STEPS
    supersample: int = 1

    def make_env(self) -> ReachingEnv:
        return ReachingEnv(self.scene, self.intrinsics, self.supersample)

    @classmethod
    def from_dataset(cls, dataset: Dataset, steps: int = EPISODE_STEPS) -> RolloutTask:
        camera = dataset.manifest["camera"]
        intrinsics = CameraIntrinsics(
            int(camera["width"]), int(camera["height"]), float(camera["fov_deg"]),
            float(camera["near"]), float(camera["far"]),
        )  # fmt: skip
        if steps < 1:
            raise ValueError(f"steps must be at least 1, got {steps}")
        return cls(dataset.scene, intrinsics, steps, dataset.supersample)


def check_render_settings(trained_on: dict | None, dataset: Dataset) -> None:
    """Refuse to evaluate a policy on frames rendered unlike its training frames
    (``trained_on``: the render settings its checkpoint recorded; ``None`` skips the check)."""
    here = dataset.render_settings
    if trained_on is None or trained_on == here:
        return
    differences = [
        f"{part}.{key} {value!r} in training, {here.get(part, {}).get(key)!r} here"
        for part, settings in trained_on.items()
        for key, value in settings.items()
        if here.get(part, {}).get(key) != value
    ]
    raise ValueError(
        f"{dataset.root} is rendered differently from the policy's training data "
        f"({'; '.join(differences)}); evaluate on a dataset generated with the same settings"
    )


def test_episodes(
    dataset: Dataset,
    trajectories: int | None = None,
    test_distractors: str = "dataset",
    test_seed: int | None = None,
) -> list[EpisodeSpec]:
    """The episodes to evaluate on.

    By default the dataset's stored test trajectories; ``test_seed`` draws fresh ones (with
    the dataset's distractor mode); ``trajectories`` keeps the first N; ``test_distractors``
    then changes their distractors (see :data:`TEST_DISTRACTORS`).
    """
    if test_distractors not in TEST_DISTRACTORS:
        raise ValueError(
            f"unknown test distractors {test_distractors!r}; "
            f"choose one of {', '.join(TEST_DISTRACTORS)}"
        )
    scene = get_scene(dataset.scene)
    stored = dataset.test_trajectories
    count = len(stored) if trajectories is None else trajectories
    if count < 1:
        raise ValueError(f"trajectories must be at least 1, got {count}")
    if test_seed is None:
        if count > len(stored):
            raise ValueError(
                f"the dataset stores {len(stored)} test trajectories, {count} were asked for; "
                "pass --test-seed to draw new ones"
            )
        specs, seed = list(stored[:count]), int(dataset.manifest["generator"]["test_seed"])
    else:
        mode = dataset.manifest["generator"]["distractors"]
        specs = [sample_episode(scene, mode, episode_rng(test_seed, j)) for j in range(count)]
        seed = test_seed
    rngs = [episode_rng(seed + _INJECTION_SEED_OFFSET, j) for j in range(count)]
    if test_distractors == "scene":
        return [
            EpisodeSpec(s.start_offset, sample_distractors(scene, "scene", rng))
            for s, rng in zip(specs, rngs, strict=True)
        ]
    if test_distractors == "random":
        return [add_random_distractors(s, scene, rng) for s, rng in zip(specs, rngs, strict=True)]
    return specs


def run_episode(
    env: ReachingEnv,
    policy: Policy,
    spec: EpisodeSpec,
    steps: int = EPISODE_STEPS,
    on_frame: Callable[[dict], None] | None = None,
) -> EpisodeResult:
    """Run ``steps`` actions of ``policy`` from ``spec``; ``on_frame`` sees every observation."""
    obs = env.reset(spec)
    policy.reset()
    distances = [env.distance()]
    for _ in range(steps):
        if on_frame is not None:
            on_frame(obs)
        obs, info = env.step(policy.act(obs))
        distances.append(info["distance"])
    if on_frame is not None:
        on_frame(obs)
    return episode_result(distances, start_yaw=spec.start_offset[5])


# --- policies across processes ------------------------------------------------------------
@dataclass(frozen=True)
class PolicySnapshot:
    """Enough to rebuild a policy module elsewhere: class path, init kwargs, CPU weights."""

    class_path: str
    init_kwargs: dict
    state_dict: dict

    @classmethod
    def of(cls, policy: Any) -> PolicySnapshot:
        state = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
        # LightningCLI records private keys such as ``_class_path`` beside the init kwargs.
        kwargs = {k: v for k, v in policy.hparams.items() if not k.startswith("_")}
        return cls(qualified_name(type(policy)), kwargs, state)

    def build(self) -> Any:
        policy = import_class(self.class_path)(**self.init_kwargs)
        policy.load_state_dict(self.state_dict)
        return policy.eval()


_WORKER: dict = {}


def _init_worker(task: RolloutTask) -> None:
    import torch

    torch.set_num_threads(1)
    _WORKER["env"] = task.make_env()
    _WORKER["task"] = task


def _run_chunk(args: tuple[PolicySnapshot, list[EpisodeSpec]]) -> list[EpisodeResult]:
    snapshot, specs = args
    policy = snapshot.build()
    task: RolloutTask = _WORKER["task"]
    return [run_episode(_WORKER["env"], policy, spec, task.steps) for spec in specs]


class RolloutRunner:
    """Runs episodes of a policy; with ``workers > 1`` in a persistent spawn pool.

    The pool is created on first use and kept for later evaluations (a rollout callback calls
    :meth:`run` every epoch); call :meth:`close` when done.
    """

    def __init__(self, task: RolloutTask, workers: int = 1):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.task = task
        self.workers = workers
        self._pool = None
        self._env: ReachingEnv | None = None

    def run(
        self,
        policy: Policy,
        episodes: Sequence[EpisodeSpec],
        progress: Callable[[int], None] | None = None,
    ) -> list[EpisodeResult]:
        """Results of every episode, in order; ``progress(n)`` after each finished chunk."""
        if self.workers == 1:
            return list(self._run_inline(policy, episodes, progress))
        if self._pool is None:
            context = multiprocessing.get_context("spawn")  # pybullet and torch dislike fork
            self._pool = context.Pool(self.workers, _init_worker, (self.task,))
        snapshot = PolicySnapshot.of(policy)
        chunks = [
            (snapshot, list(episodes[i : i + _EPISODES_PER_TASK]))
            for i in range(0, len(episodes), _EPISODES_PER_TASK)
        ]
        results: list[EpisodeResult] = []
        for chunk in self._pool.imap(_run_chunk, chunks):
            results += chunk
            if progress:
                progress(len(chunk))
        return results

    @contextlib.contextmanager
    def _inline(self, policy: Policy) -> Iterator[ReachingEnv]:
        """This process's environment; a policy in training mode is put back in it after
        (``act`` switches to eval mode, as BatchNorm must be for control)."""
        if self._env is None:
            self._env = self.task.make_env()
        was_training = getattr(policy, "training", False)
        try:
            yield self._env
        finally:
            if was_training:
                policy.train()

    def _run_inline(self, policy, episodes, progress) -> Iterator[EpisodeResult]:
        with self._inline(policy) as env:
            for spec in episodes:
                yield run_episode(env, policy, spec, self.task.steps)
                if progress:
                    progress(1)

    def record(self, policy: Policy, spec: EpisodeSpec) -> tuple[EpisodeResult, list[dict]]:
        """One episode run inline, with every observation kept (for animations)."""
        frames: list[dict] = []
        with self._inline(policy) as env:
            result = run_episode(env, policy, spec, self.task.steps, frames.append)
        return result, frames

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool.join()
            self._pool = None
        if self._env is not None:
            self._env.close()
            self._env = None

    def __enter__(self) -> RolloutRunner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
