"""Benchmark: closed-loop rollout steps/s against a bare render + forward loop, as ratios.

The bare loop steps the simulator (``make_env(dataset.task)``) and runs the network on the same
test episodes in this process, without the rollout machinery. ``RolloutRunner(task, workers)``
is measured with one worker (inline) and two (processes), its pool started outside the timing.
Budgets (bench/budgets.py): one worker at least 0.85x the bare loop; two workers at least 1.6x
one. Prints an ``ok`` / ``MISSED`` line per budget and exits 1 when one is missed, or 2 with a
one-line error when the dataset is missing.

    python bench/rollout.py [--data data/scene1] [--episodes 40]
"""

from __future__ import annotations

import argparse
import sys
import time

import torch
from budgets import ROLLOUT_ONE_WORKER, ROLLOUT_TWO_WORKERS, check, exit_code, no_dataset

from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.eval.episodes import test_episodes
from lit_attention.eval.rollout import RolloutRunner
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.preprocess import observation_inputs
from lit_attention.sim.task import Task, make_env


def bare_loop(policy, task: Task, episodes) -> float:
    with make_env(task) as env, torch.no_grad():
        start = time.perf_counter()
        for spec in episodes:
            obs = env.reset(spec)
            for _ in range(task.episode_steps):
                inputs = observation_inputs(obs, policy.input_spec)
                action = policy({k: torch.from_numpy(v) for k, v in inputs.items()})[0]
                obs, _ = env.step(action.double().numpy())
        return len(episodes) * task.episode_steps / (time.perf_counter() - start)


def runner_rate(policy, task: Task, episodes, workers: int) -> float:
    with RolloutRunner(task, workers) as runner:
        runner.run(policy, episodes[:workers])  # start the pool outside the timing
        start = time.perf_counter()
        runner.run(policy, episodes)
        return len(episodes) * task.episode_steps / (time.perf_counter() - start)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--episodes", type=int, default=40)
    args = parser.parse_args()
    try:
        dataset = open_dataset(args.data, verify=False)
    except DatasetError as error:
        return no_dataset(args.data, error)
    torch.set_num_threads(1)  # the same single thread each rollout worker uses
    task = dataset.task
    episodes = test_episodes(dataset, min(args.episodes, len(dataset.test_trajectories)))
    policy = HardAttentionPolicy(32, 24, "coord").eval()
    bare = bare_loop(policy, task, episodes)
    one = runner_rate(policy, task, episodes, workers=1)
    two = runner_rate(policy, task, episodes, workers=2)
    print(f"{len(episodes)} episodes of {task.episode_steps} steps, {task.scene}")
    print(f"bare render+forward : {bare:7.1f} steps/s")
    print(f"runner, 1 worker    : {one:7.1f} steps/s")
    print(f"runner, 2 workers   : {two:7.1f} steps/s")
    return exit_code(
        [
            check("rollout 1 worker / bare loop", one / bare, ROLLOUT_ONE_WORKER),
            check("rollout 2 workers / 1 worker", two / one, ROLLOUT_TWO_WORKERS),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
