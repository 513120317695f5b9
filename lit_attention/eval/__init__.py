"""Closed-loop evaluation: episodes, rollouts, metrics and visualisations (anything that acts).

``evaluate_policy(policy, task, episodes, workers)`` runs anything with ``reset()`` and
``act(obs)``; ``summarise(results)`` turns its results into the ``result.json`` payload.
"""

from lit_attention.eval.episodes import test_episodes
from lit_attention.eval.metrics import EpisodeResult, summarise
from lit_attention.eval.rollout import RolloutError, evaluate_policy

__all__ = ["EpisodeResult", "RolloutError", "evaluate_policy", "summarise", "test_episodes"]
