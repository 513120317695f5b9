"""Rollout worker pools: the same results as inline, recovery from a dead worker, bounded hangs.

The test policies live at module level here: spawned workers unpickle them by reference, and
they import this module as ``tests.test_rollout_workers`` (``tests`` is a package and pytest
puts the repository root on ``sys.path``, which spawn hands to its children).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from lit_attention import keys
from lit_attention.eval.rollout import RolloutError, RolloutRunner, evaluate_policy
from lit_attention.eval.snapshots import snapshot_of
from lit_attention.sim.camera_robot import CameraIntrinsics
from lit_attention.sim.layout import episode_rng, sample_episode
from lit_attention.sim.scenes import get_scene
from lit_attention.sim.task import Task

TASK = Task("scene1", CameraIntrinsics(64, 48)).with_steps(4)


@pytest.fixture(scope="module")
def episodes():
    scene = get_scene(TASK.scene)
    return [sample_episode(scene, "scene", episode_rng(7, j)) for j in range(6)]


@pytest.fixture(autouse=True)
def no_leftover_workers():
    """Every test must leave no worker process behind."""
    yield
    deadline = time.monotonic() + 5
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert multiprocessing.active_children() == []


class Proportional:
    """Plain Python: moves along the target's position in the camera frame."""

    gain = 0.5

    def reset(self) -> None:
        pass

    def act(self, obs) -> np.ndarray:
        action = np.zeros(6)
        action[:3] = self.gain * np.asarray(obs[keys.RELATIVE_POSE][:3], dtype=np.float64)
        return action


def meet_other_worker(folder: str, timeout: float = 20.0) -> None:
    """Leave a file named after this process in ``folder`` and wait until two processes have:
    the chunks then run on two workers at once."""
    Path(folder, str(os.getpid())).touch()
    deadline = time.monotonic() + timeout
    while len(list(Path(folder).iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)


@dataclass
class MeetsOtherWorker(Proportional):
    folder: str

    def reset(self) -> None:
        meet_other_worker(self.folder)


@dataclass
class KillsWorker(Proportional):
    """Kills its own process on its first action, once both workers are busy, while
    ``folder``/killed does not exist (only one worker wins the exclusive create); every time
    if ``always``."""

    folder: str
    always: bool = False

    @property
    def marker(self) -> Path:
        return Path(self.folder, "killed")

    def reset(self) -> None:
        if not self.always and not self.marker.exists():
            meet_other_worker(str(Path(self.folder, "workers")))

    def act(self, obs) -> np.ndarray:
        if self.always:
            os.kill(os.getpid(), signal.SIGKILL)
        try:
            os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return super().act(obs)
        os.kill(os.getpid(), signal.SIGKILL)
        raise AssertionError("unreachable")


class Hangs(Proportional):
    def act(self, obs) -> np.ndarray:
        time.sleep(3600)
        raise AssertionError("unreachable")


class Fails(Proportional):
    def act(self, obs) -> np.ndarray:
        raise ValueError("policy failed on purpose")


@dataclass(frozen=True)
class GainSnapshot:
    """A custom snapshot: the worker builds a :class:`Proportional` with another gain."""

    gain: float

    def build(self) -> Proportional:
        policy = Proportional()
        policy.gain = self.gain
        return policy


class OwnSnapshot(Proportional):
    """Unpicklable itself (holds a lock): only its snapshot can reach a worker."""

    def __init__(self) -> None:
        self.lock = threading.Lock()

    def snapshot(self) -> GainSnapshot:
        return GainSnapshot(gain=0.1)


def final(results) -> list[tuple[float, bool]]:
    return [(r.final_distance, r.success) for r in results]


def test_two_workers_match_inline(episodes, tmp_path: Path):
    episodes = episodes[:4]  # one chunk of the pool's largest size, were it not split
    inline = evaluate_policy(Proportional(), TASK, episodes, workers=1)
    pooled = evaluate_policy(MeetsOtherWorker(str(tmp_path)), TASK, episodes, workers=2)
    assert pooled == inline  # every distance of every episode, in order
    assert len({r.final_distance for r in inline}) == len(episodes)  # order is detectable
    assert len(list(tmp_path.iterdir())) == 2  # both workers had episodes to run


def test_dead_worker_is_replaced_and_its_episodes_rerun(episodes, tmp_path: Path):
    (tmp_path / "workers").mkdir()
    done = []
    pooled = evaluate_policy(
        KillsWorker(str(tmp_path)), TASK, episodes, workers=2, progress=done.append
    )
    assert (tmp_path / "killed").exists()  # a worker did die, with the other one busy
    assert pooled == evaluate_policy(Proportional(), TASK, episodes, workers=1)
    assert sum(done) == len(episodes)  # progress counts every episode once


def test_worker_dying_every_time_raises(episodes, tmp_path: Path):
    start = time.monotonic()
    with pytest.raises(RolloutError, match="died twice"):
        evaluate_policy(KillsWorker(str(tmp_path), always=True), TASK, episodes, workers=2)
    assert time.monotonic() - start < 60


def test_hanging_episode_times_out_and_kills_the_pool(episodes):
    runner = RolloutRunner(TASK, workers=2, episode_timeout=2)
    start = time.monotonic()
    with pytest.raises(RolloutError, match="longer than 2 s"):
        runner.run(Hangs(), episodes)
    assert time.monotonic() - start < 30
    assert runner._pool is None  # killed, not left running
    assert multiprocessing.active_children() == []
    runner.close()


def test_policy_error_propagates_and_kills_the_pool(episodes):
    with RolloutRunner(TASK, workers=2) as runner:
        with pytest.raises(ValueError, match="on purpose"):
            runner.run(Fails(), episodes)
        assert runner._pool is None
        assert multiprocessing.active_children() == []


def test_policy_snapshot_is_what_the_worker_runs(episodes):
    policy = OwnSnapshot()
    assert snapshot_of(policy) == GainSnapshot(0.1)
    pooled = evaluate_policy(policy, TASK, episodes, workers=2)
    assert pooled == evaluate_policy(GainSnapshot(0.1).build(), TASK, episodes, workers=1)
    assert final(pooled) != final(evaluate_policy(Proportional(), TASK, episodes, workers=1))


def test_persistent_pool_gives_the_same_results_twice(episodes):
    with RolloutRunner(TASK, workers=2) as runner:
        first = runner.run(Proportional(), episodes)
        pool = runner._pool
        second = runner.run(Proportional(), episodes[::-1])
        assert runner._pool is pool  # the same workers served both evaluations
        third = runner.run(Proportional(), episodes)
    assert second == first[::-1]
    assert third == first
    assert runner._pool is None


def test_a_recurrent_policy_keeps_one_state_per_episode_in_the_workers(episodes):
    import torch

    from lit_attention.models.recurrent import RecurrentBaseline

    torch.manual_seed(0)
    policy = RecurrentBaseline("relative").eval()
    inline = evaluate_policy(policy, TASK, episodes[:4], workers=1)
    pooled = evaluate_policy(policy, TASK, episodes[:4], workers=2)
    assert pooled == inline  # each episode starts from a cleared state, wherever it runs
    alone = evaluate_policy(policy, TASK, episodes[2:3], workers=1)
    assert alone[0] == inline[2]  # and carries nothing over from the episode before


def test_an_episode_bar_in_a_log_redraws_seldom(capsys):
    import time

    from lit_attention.eval.progress import episode_bar

    advance = episode_bar("episodes")(40)
    for _ in range(40):  # 0.6 s: a terminal's bar would redraw about six times
        time.sleep(0.015)
        advance(1)
    drawn = capsys.readouterr().err.count("episodes:")  # stderr is a file here, not a terminal
    assert 1 < drawn <= 3  # the start and the finish, not one line per episode
