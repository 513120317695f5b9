"""Benchmark: closed-loop rollout steps/s against a bare render + forward loop.

The bare loop steps the simulator and runs the network on the same episodes in this process,
without the rollout machinery. The runner is measured with one worker (inline) and two
(processes). Budgets: one worker at least 0.85x the bare loop; two workers at least 1.6x one.

    python bench/rollout.py [--data data/scene1] [--episodes 40]
"""

from __future__ import annotations

import argparse
import time

import torch

from lit_attention.data.cache import open_dataset
from lit_attention.eval.rollout import RolloutRunner, RolloutTask, test_episodes
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.preprocess import observation_inputs


def bare_loop(policy, task: RolloutTask, episodes) -> float:
    with task.make_env() as env, torch.no_grad():
        start = time.perf_counter()
        for spec in episodes:
            obs = env.reset(spec)
            for _ in range(task.steps):
                inputs = observation_inputs(obs, policy.input_spec)
                action = policy({k: torch.from_numpy(v) for k, v in inputs.items()})[0]
                obs, _ = env.step(action.double().numpy())
        return len(episodes) * task.steps / (time.perf_counter() - start)


def runner_rate(policy, task: RolloutTask, episodes, workers: int) -> float:
    with RolloutRunner(task, workers) as runner:
        runner.run(policy, episodes[:workers])  # start the pool outside the timing
        start = time.perf_counter()
        runner.run(policy, episodes)
        return len(episodes) * task.steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--episodes", type=int, default=40)
    args = parser.parse_args()
    torch.set_num_threads(1)  # the same single thread each rollout worker uses
    dataset = open_dataset(args.data, verify=False)
    task = RolloutTask.from_dataset(dataset)
    episodes = test_episodes(dataset, min(args.episodes, len(dataset.test_trajectories)))
    policy = HardAttentionPolicy(32, 24, "coord").eval()
    bare = bare_loop(policy, task, episodes)
    one = runner_rate(policy, task, episodes, workers=1)
    two = runner_rate(policy, task, episodes, workers=2)
    print(f"bare render+forward : {bare:7.1f} steps/s")
    print(f"runner, 1 worker    : {one:7.1f} steps/s  ratio to bare  {one / bare:.2f} (>= 0.85)")
    print(f"runner, 2 workers   : {two:7.1f} steps/s  ratio to 1 wkr {two / one:.2f} (>= 1.60)")


if __name__ == "__main__":
    main()
