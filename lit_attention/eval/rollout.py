"""Closed-loop rollouts of a policy in the simulator, inline or in a pool of processes.

:func:`evaluate_policy` is the library entry point (stable-baselines3's ``evaluate_policy`` is
its model): anything with ``reset()`` / ``act(obs)`` runs the episodes of a :class:`Task`.
To reach worker processes a policy travels as a *snapshot* (:func:`snapshot_of`): its own
``snapshot()`` if it has one, else class path, hyperparameters and weights for a module, else
the pickled object. Workers rebuild it on the CPU with one thread, so they never compete for
cores. When a worker dies the pool is replaced and the episodes that were in flight rerun,
once; an episode that runs past ``episode_timeout`` (timed from its own start, read from memory
the workers share) ends the evaluation with :class:`RolloutError` instead of a hang. A failed
evaluation kills its pool, so no worker outlives it.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor, wait
from concurrent.futures import TimeoutError as FutureTimeoutError
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from lit_attention.eval.closed_loop import run_episode
from lit_attention.eval.metrics import EpisodeResult
from lit_attention.eval.snapshots import PolicySnapshot, snapshot_of
from lit_attention.policy import Policy
from lit_attention.sim.env import ReachingEnv
from lit_attention.sim.scenes import EpisodeSpec
from lit_attention.sim.task import Task, make_env

if TYPE_CHECKING:
    from lit_attention.sim.perturb import Perturbation

_WATCH_S = 0.25  # how often the parent reads the workers' episode start times


EPISODE_TIMEOUT_S = 120.0
"""Longest an episode may take in a worker (29 steps take about a second; a stuck renderer or
policy would otherwise hang the evaluation)."""
WORKER_START_TIMEOUT_S = 300.0
"""Longest a rollout worker may take to start (imports, environment) and build the policy
before its first episode; generous, since a loaded machine starts processes slowly."""


class RolloutError(RuntimeError):
    """An evaluation that could not complete (workers died twice, or an episode hung)."""


_WORKER: dict = {}


def _environment(task: Task, perturbation: Perturbation | None, grounding: bool) -> ReachingEnv:
    """The environment of ``task``, perturbed and rendering the target's mask as asked."""
    if perturbation is None and not grounding:
        return make_env(task)
    return make_env(task, perturbation=perturbation, segmentation=grounding)


def _init_worker(task: Task, clock, perturbation: Perturbation | None, grounding: bool) -> None:
    import torch

    torch.set_num_threads(1)
    _WORKER["env"] = _environment(task, perturbation, grounding)
    _WORKER["task"] = task
    _WORKER["clock"] = clock
    _WORKER["grounding"] = grounding


def _policy(snapshot: PolicySnapshot, token: str) -> Policy:
    """The policy of evaluation ``token``, built once per worker and evaluation."""
    if _WORKER.get("token") != token:
        _WORKER["policy"], _WORKER["token"] = snapshot.build(), token
    return _WORKER["policy"]


def _run_chunk(
    snapshot: PolicySnapshot, token: str, slot: int, specs: list[EpisodeSpec]
) -> list[EpisodeResult]:
    """Run ``specs`` in this worker, writing each episode's start time to ``clock[slot]`` (the
    parent's watchdog reads it: shared memory, no lock a dying worker could leave held)."""
    policy = _policy(snapshot, token)
    env, clock, steps = _WORKER["env"], _WORKER["clock"], _WORKER["task"].episode_steps
    results = []
    for spec in specs:
        clock[slot] = time.time()
        results.append(run_episode(env, policy, spec, steps, grounding=_WORKER["grounding"]))
    return results


@dataclass
class _Chunk:
    start: int  # index of its first episode
    specs: list[EpisodeSpec]
    attempts: int = 0
    slot: int = 0  # its place in the pool's clock while it runs
    submitted: float = 0.0  # time.time() when it was handed to the pool

    @property
    def span(self) -> str:
        return f"{self.start}..{self.start + len(self.specs) - 1}"


class RolloutRunner:
    """Runs episodes of a policy; with ``workers > 1`` in a persistent spawn pool.

    The pool is created on first use and kept for later evaluations (a rollout callback calls
    :meth:`run` every epoch); call :meth:`close` when done. In a pool every episode is bounded
    by ``episode_timeout`` seconds (a worker has :data:`WORKER_START_TIMEOUT_S` to start and
    build the policy). When a worker dies the pool is replaced and the episodes that were in
    flight run again, once; an evaluation that fails kills the pool, so no worker outlives it.
    """

    def __init__(
        self,
        task: Task,
        workers: int = 1,
        episode_timeout: float = EPISODE_TIMEOUT_S,
        perturbation: Perturbation | None = None,
        grounding: bool = False,
    ):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        if episode_timeout <= 0:
            raise ValueError(f"episode_timeout must be positive, got {episode_timeout}")
        self.task = task
        self.perturbation = perturbation  # an evaluation-only change of the episodes
        self.grounding = grounding  # render the target's mask; say where the policy looked
        self.workers = workers
        self.episode_timeout = episode_timeout
        self._pool: ProcessPoolExecutor | None = None
        self._clock: Any = None  # the pool's shared episode start times, one slot per chunk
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
        snapshot, token = snapshot_of(policy), uuid.uuid4().hex
        # One episode a chunk, the policy built once per worker: the workers stay evenly
        # loaded to the end.
        queue = [_Chunk(i, [spec]) for i, spec in enumerate(episodes)]
        results: dict[int, list[EpisodeResult]] = {}
        running: dict[Future, _Chunk] = {}
        try:
            while queue or running:
                while queue and len(running) < self.workers:  # at most a chunk per worker
                    self._submit(snapshot, token, queue.pop(0), running)
                done, _ = wait(
                    running, timeout=self._time_left(running), return_when=FIRST_COMPLETED
                )
                if not done:
                    self._check_deadlines(running)
                    continue
                broken = self._collect(done, running, results, progress)
                if broken:
                    self._kill_pool()  # a broken pool accepts no more work
                    # every other chunk in flight ran in the same pool and has now ended too
                    wait(running, timeout=30)
                    broken += self._collect(list(running), running, results, progress)
                    queue[:0] = self._retry(broken)
        except BaseException:
            self._kill_pool()
            raise
        return [result for start in sorted(results) for result in results[start]]

    def _submit(self, snapshot: PolicySnapshot, token: str, chunk: _Chunk, running: dict) -> None:
        pool = self._executor()
        chunk.slot = min(set(range(self.workers)) - {c.slot for c in running.values()})
        self._clock[chunk.slot] = 0.0
        chunk.submitted = time.time()
        running[pool.submit(_run_chunk, snapshot, token, chunk.slot, chunk.specs)] = chunk

    def _deadline(self, chunk: _Chunk) -> float:
        started = self._clock[chunk.slot]  # the start of its latest episode, 0 before the first
        if started > 0.0:
            return started + self.episode_timeout
        return chunk.submitted + WORKER_START_TIMEOUT_S

    def _time_left(self, running: dict[Future, _Chunk]) -> float:
        """How long to wait for a result: until the first deadline, but at most
        :data:`_WATCH_S`, since a worker starting an episode moves its chunk's deadline."""
        left = min(self._deadline(c) for c in running.values()) - time.time()
        return min(max(0.0, left), _WATCH_S)

    def _check_deadlines(self, running: dict[Future, _Chunk]) -> None:
        now = time.time()
        for chunk in running.values():
            if self._deadline(chunk) > now:
                continue
            if self._clock[chunk.slot] > 0.0:
                raise RolloutError(
                    f"an episode ran longer than {self.episode_timeout:g} s in a rollout worker "
                    f"(episodes {chunk.span}; a stuck renderer or policy); the evaluation was "
                    "stopped"
                )
            raise RolloutError(
                f"a rollout worker did not start episodes {chunk.span} within "
                f"{WORKER_START_TIMEOUT_S:g} s (a stuck worker start or policy build); the "
                "evaluation was stopped"
            )

    @staticmethod
    def _collect(futures, running, results, progress) -> list[_Chunk]:
        """Take finished ``futures`` out of ``running`` into ``results``; the chunks whose
        worker died come back. Any other error (the policy's own) is raised."""
        broken = []
        for future in futures:
            chunk = running.pop(future)
            try:
                results[chunk.start] = future.result(timeout=0)
            except (BrokenProcessPool, CancelledError, FutureTimeoutError):
                broken.append(chunk)
                continue
            if progress:
                progress(len(chunk.specs))
        return broken

    @staticmethod
    def _retry(broken: list[_Chunk]) -> list[_Chunk]:
        """Chunks in flight when a worker died go again on a fresh pool, once."""
        for chunk in broken:
            chunk.attempts += 1
        if failed := sorted((c for c in broken if c.attempts > 1), key=lambda c: c.start):
            raise RolloutError(
                "a rollout worker died twice (killed, out of memory, or a crash in the "
                f"simulator or policy) while running episodes {', '.join(c.span for c in failed)}"
                "; the evaluation was stopped"
            )
        return sorted(broken, key=lambda c: c.start)

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            context = multiprocessing.get_context("spawn")  # pybullet and torch dislike fork
            self._clock = context.RawArray("d", self.workers)
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=context,
                initializer=_init_worker,
                initargs=(self.task, self._clock, self.perturbation, self.grounding),
            )
        return self._pool

    def _kill_pool(self) -> None:
        """Kill every worker now and wait until they are gone."""
        if self._pool is None:
            return
        for process in list((getattr(self._pool, "_processes", None) or {}).values()):
            process.kill()
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool, self._clock = None, None

    @contextlib.contextmanager
    def _inline(self, policy: Policy) -> Iterator[ReachingEnv]:
        """This process's environment; a policy in training mode is put back in it after
        (``act`` switches to eval mode, as BatchNorm must be for control)."""
        if self._env is None:
            self._env = _environment(self.task, self.perturbation, self.grounding)
        was_training = getattr(policy, "training", False)
        try:
            yield self._env
        finally:
            if was_training:
                policy.train()

    def _run_inline(self, policy, episodes, progress) -> Iterator[EpisodeResult]:
        with self._inline(policy) as env:
            for spec in episodes:
                yield run_episode(env, policy, spec, self.task.episode_steps,
                                  grounding=self.grounding)  # fmt: skip
                if progress:
                    progress(1)

    def record(self, policy: Policy, spec: EpisodeSpec) -> tuple[EpisodeResult, list[dict]]:
        """One episode run inline, with every observation kept (for animations)."""
        frames: list[dict] = []
        with self._inline(policy) as env:
            result = run_episode(env, policy, spec, self.task.episode_steps, frames.append)
        return result, frames

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool, self._clock = None, None
        if self._env is not None:
            self._env.close()
            self._env = None

    def __enter__(self) -> RolloutRunner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def evaluate_policy(
    policy: Policy,
    task: Task,
    episodes: Sequence[EpisodeSpec],
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    episode_timeout: float = EPISODE_TIMEOUT_S,
    perturbation: Perturbation | None = None,
    grounding: bool = False,
) -> list[EpisodeResult]:
    """Run every episode of ``task`` with ``policy`` (anything that acts), in order.

    ``workers > 1`` runs them in that many processes; ``progress(n)`` is called as episodes
    finish. ``perturbation`` changes every episode the same evaluation-only way
    (:mod:`lit_attention.sim.perturb`); ``grounding`` records where the policy looked.
    Summarise the results with :func:`lit_attention.eval.metrics.summarise`.
    """
    with RolloutRunner(task, workers, episode_timeout, perturbation, grounding) as runner:
        return runner.run(policy, episodes, progress)
