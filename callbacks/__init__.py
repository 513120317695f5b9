"""Lightning callbacks: closed-loop rollout evaluation and the non-finite guard."""

from callbacks.guard import NonFiniteError, NonFiniteGuard
from callbacks.rollout import RolloutEvaluation, RolloutMetrics

__all__ = ["NonFiniteError", "NonFiniteGuard", "RolloutEvaluation", "RolloutMetrics"]
