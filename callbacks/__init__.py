"""Lightning callbacks: closed-loop rollout evaluation."""

from callbacks.rollout import RolloutEvaluation

__all__ = ["RolloutEvaluation"]
