"""Closed-loop metrics (thesis section 5.2.1): success within 3 cm after a fixed number of
steps, final and minimum distance, and success over a range of thresholds."""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass

import numpy as np

from lit_attention.eval.grounding import grounding_summary
from lit_attention.sim.env import SUCCESS_DISTANCE
from lit_attention.sim.expert import SLOWDOWN_RADIUS

THRESHOLDS_M = tuple(round(0.005 * k, 3) for k in range(1, 91))
"""0.5 cm to 45 cm in 0.5 cm steps, the range of the thesis's threshold curves (figure 5.4)."""
YAW_BANDS = (0.0, 0.3, 0.6, np.inf)
"""Bands of the start pose's |yaw offset| (rad) for the success breakdown: reading the yaw
from the target's texture is the hardest part of the task at the start."""


@dataclass(frozen=True)
class EpisodeResult:
    """One closed-loop episode."""

    final_distance: float
    min_distance: float
    success: bool
    steps: int
    start_yaw: float = 0.0  # the start pose's yaw offset (rad)
    distances: tuple[float, ...] = ()  # to the target point, at the start and after each step
    failure: str | None = None  # the environment's reason, where it gives one (disc insertion)
    grounding: dict | None = None  # where the policy looked (eval.grounding), when measured

    def to_dict(self) -> dict:
        out = asdict(self)
        out["distances"] = list(self.distances)
        return out


def episode_result(
    distances: list[float], success: bool, start_yaw: float = 0.0, failure: str | None = None
) -> EpisodeResult:
    """Summarise one episode: the distances to the target point at the start and after every
    step, and the environment's verdict (and reason of a failure) on its last step."""
    return EpisodeResult(
        float(distances[-1]), float(min(distances)), bool(success), len(distances) - 1,
        float(start_yaw), tuple(float(d) for d in distances), None if success else failure,
    )  # fmt: skip


def success_by_start_yaw(results: list[EpisodeResult]) -> dict[str, dict]:
    """Success rate and episode count per band of |start yaw| (:data:`YAW_BANDS`)."""
    yaw = np.abs([r.start_yaw for r in results])
    success = np.array([r.success for r in results])
    bands = {}
    for low, high in zip(YAW_BANDS[:-1], YAW_BANDS[1:], strict=True):
        inside = (yaw >= low) & (yaw < high)
        name = f"{low:g}-{high:g}" if np.isfinite(high) else f">{low:g}"
        rate = float(success[inside].mean()) if inside.any() else None
        bands[name] = {"success_rate": rate, "episodes": int(inside.sum())}
    return bands


def threshold_curve(final_distances: np.ndarray) -> dict[str, float]:
    """Success rate at every threshold of :data:`THRESHOLDS_M` (keys in metres)."""
    final_distances = np.asarray(final_distances, dtype=np.float64)
    return {f"{t:.3f}": float(np.mean(final_distances < t)) for t in THRESHOLDS_M}


def failure_phases(
    results: list[EpisodeResult], success_distance: float = SUCCESS_DISTANCE
) -> dict:
    """Where the failed episodes went wrong, by the phase of the approach they last reached.

    ``far``: never inside the expert's 0.11 m slow-down radius; ``slow_down``: inside it but
    never within the success distance; ``hover``: within the success distance at some step,
    then away from it at the end (``left_at_step``: the step after which it stayed away, one
    per such episode). Episodes recorded without per-step distances are not counted.
    """
    phases = {"far": 0, "slow_down": 0, "hover": 0, "left_at_step": []}
    for result in results:
        if result.success or not result.distances:
            continue
        distances = np.asarray(result.distances)
        close = np.flatnonzero(distances < success_distance)
        if close.size:
            phases["hover"] += 1
            phases["left_at_step"].append(int(close[-1]) + 1)
        elif distances.min() <= SLOWDOWN_RADIUS:
            phases["slow_down"] += 1
        else:
            phases["far"] += 1
    return phases


def summarise_task(results: list[EpisodeResult], task) -> dict:
    """:func:`summarise` by the task's own success rule (every rollout's summary)."""
    return summarise(results, task.success_distance, task.judged_by_distance)


def summarise(
    results: list[EpisodeResult],
    success_distance: float = SUCCESS_DISTANCE,
    by_distance: bool = True,
) -> dict:
    """The ``result.json`` payload: rates, distances, the threshold curve and every episode
    (``success_distance``: the task's rule, reported and used to sort the failures). For a
    task not judged by the final distance (``by_distance`` false: the disc task) the curve is
    still over the distance to the end point, but no threshold of it is the rule, so
    ``success_threshold_m`` and the approach's ``failures_by_phase`` are ``None``."""
    if not results:
        raise ValueError("no episodes to summarise")
    final = np.array([r.final_distance for r in results])
    return {
        "success_rate": float(np.mean([r.success for r in results])),
        "mean_final_distance": float(final.mean()),
        "std_final_distance": float(final.std()),
        "mean_min_distance": float(np.mean([r.min_distance for r in results])),
        "success_threshold_m": success_distance if by_distance else None,
        "episodes_count": len(results),
        "threshold_curve": threshold_curve(final),
        "success_by_start_yaw": success_by_start_yaw(results),
        "failures_by_phase": failure_phases(results, success_distance) if by_distance else None,
        "failures_by_reason": dict(Counter(r.failure for r in results if r.failure)),
        "grounding": grounding_summary(
            [r.grounding for r in results], [r.success for r in results]
        ),
        "episodes": [r.to_dict() for r in results],
    }
