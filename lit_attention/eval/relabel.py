"""DAgger's data collection: a policy's own rollouts, relabelled by the analytic expert.

Each episode runs the policy closed-loop (or, with probability ``beta`` at each step, the
expert: DAgger's mixture), and every observation it visits becomes a frame whose label is the
expert's action at that camera pose (:func:`lit_attention.sim.expert.expert_action`). One
episode becomes one new demonstration. Collection runs inline, so each episode's mixture draws
come from that episode's own random stream and a rerun collects the same frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lit_attention import keys
from lit_attention.eval.closed_loop import run_episode
from lit_attention.policy import Policy
from lit_attention.sim.expert import Demonstration, ExpertPolicy
from lit_attention.sim.layout import episode_rng
from lit_attention.sim.scenes import EpisodeSpec
from lit_attention.sim.task import Task, make_env

DAGGER_SEED = 11
"""Default seed of the DAgger rollouts' start offsets: apart from the demonstrations' (0), the
validation episodes' (7) and the test trajectories' (2019)."""
VALIDATION_EPISODES = 50
"""Validation episodes rolled out after each DAgger round (as the closed-loop selection
config rolls out)."""
MIXTURE_STREAM = 2
"""The spawn-key stream of an episode's expert-or-policy draws (1 is the DART noise's)."""


@dataclass
class ExpertMixture:
    """Acts as the expert with probability ``beta`` at each step, else as ``policy``.

    The policy acts on every frame, so a recurrent policy's state follows the episode whoever
    moved the camera."""

    policy: Policy
    expert: Policy
    beta: float
    rng: np.random.Generator

    def reset(self) -> None:
        self.policy.reset()
        self.expert.reset()

    def act(self, observation: dict[str, Any]) -> np.ndarray:
        action = self.policy.act(observation)
        if self.beta > 0.0 and self.rng.random() < self.beta:
            return self.expert.act(observation)
        return action


def relabelled_demo(observations: Sequence[dict[str, Any]], expert: ExpertPolicy) -> dict:
    """The cache arrays of one episode's observations, each labelled by the expert."""
    samples = [
        {**obs, keys.ACTION: expert.act(obs), keys.IS_BACKTRACK: False} for obs in observations
    ]
    return Demonstration(samples).arrays()


def collect(
    policy: Policy,
    task: Task,
    episodes: Sequence[EpisodeSpec],
    beta: float,
    seed: int,
    first_index: int = 0,
    progress: Callable[[int], None] | None = None,
) -> tuple[list[dict], list[dict]]:
    """Roll out ``policy`` (mixed with the expert at ``beta``) on ``episodes`` and return
    each episode's relabelled arrays and its summary (success, final distance). Episode ``j``
    draws its mixture from ``episode_rng(seed, first_index + j, MIXTURE_STREAM)``."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta must be in 0..1, got {beta}")
    expert = task.expert()
    demos, summaries = [], []
    env = make_env(task)
    try:
        for j, spec in enumerate(episodes):
            rng = episode_rng(seed, first_index + j, MIXTURE_STREAM)
            actor = ExpertMixture(policy, expert, beta, rng)
            observations: list[dict] = []
            result = run_episode(env, actor, spec, task.episode_steps, observations.append)
            demos.append(relabelled_demo(observations, expert))
            summaries.append({"success": result.success, "final_distance": result.final_distance})
            if progress:
                progress(1)
    finally:
        env.close()
    return demos, summaries
