"""Lightning callbacks: closed-loop rollout evaluation, keypoint tracks, the non-finite guard."""

from callbacks.guard import NonFiniteError, NonFiniteGuard
from callbacks.keypoints import KeypointTracks
from callbacks.rollout import RolloutEvaluation, RolloutMetrics

__all__ = [
    "KeypointTracks",
    "NonFiniteError",
    "NonFiniteGuard",
    "RolloutEvaluation",
    "RolloutMetrics",
]
