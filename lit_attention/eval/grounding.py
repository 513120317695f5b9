"""Grounding: whether a policy looked at the target, step by step, against the target's pixel
mask from the renderer's segmentation buffer (``keys.TARGET_MASK``).

How it is read depends on what the policy can say (:class:`~lit_attention.policy.Gaze`):

- a window (the crops, the heuristic, the RL agent, MetaSTN): the share of the target's mask
  inside the window, and the window centre's distance to the target pixel;
- an attention map (soft attention) or, for a network without either, its input-gradient
  saliency: the map's mass inside the (resized) mask, beside the mask's share of the image
  (what a map spread evenly would put there);
- keypoints (the keypoint controller): the distance of the nearest keypoint to the mask.

A step is *on target* when the window holds at least half of the target's pixels, the map
puts at least :data:`MASS_OVER_CHANCE` times its even share on them, or a keypoint lies within
:data:`KEYPOINT_RADIUS_PX` of them. An episode's grounding is the share of its steps on target
(steps where the target is out of view do not count); it *lost the target* below
:data:`LOST_BELOW`.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from lit_attention import keys
from lit_attention.policy import Gaze

WINDOW_SHARE_ON_TARGET = 0.5  # a window holding half of the target's pixels looks at it
MASS_OVER_CHANCE = 2.0  # an attention map with twice its even share on the target attends it
KEYPOINT_RADIUS_PX = 3.0  # a keypoint within 3 px of the target's pixels tracks it
LOST_BELOW = 0.5  # an episode on target at fewer than half its steps lost the target


def step_grounding(gaze: Gaze, mask: np.ndarray, target_pixel: np.ndarray) -> dict[str, float]:
    """The grounding figures of one step whose target is in view (``mask`` not empty)."""
    if gaze.kind == "window":
        x0, y0, x1, y1 = np.round(np.asarray(gaze.box, dtype=np.float64)).astype(int)
        inside = mask[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)].sum() / mask.sum()
        centre = np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0])
        distance = float(np.linalg.norm(centre - np.asarray(target_pixel, dtype=np.float64)))
        return {"mask_in_window": float(inside), "centre_distance_px": distance,
                "on_target": float(inside >= WINDOW_SHARE_ON_TARGET)}  # fmt: skip
    if gaze.kind == "keypoints":
        outside = np.ascontiguousarray((~mask).astype(np.uint8))
        to_mask = cv2.distanceTransform(outside, cv2.DIST_L2, 3)
        points = np.asarray(gaze.keypoints, dtype=np.float64)
        cols = np.clip(points[:, 0].astype(int), 0, mask.shape[1] - 1)
        rows = np.clip(points[:, 1].astype(int), 0, mask.shape[0] - 1)
        nearest = float(to_mask[rows, cols].min())
        return {"keypoint_distance_px": nearest, "on_target": float(nearest <= KEYPOINT_RADIUS_PX)}
    weights = np.abs(np.asarray(gaze.attention, dtype=np.float64))
    weights = cv2.resize(weights, mask.shape[::-1], interpolation=cv2.INTER_LINEAR)
    total = weights.sum()
    mass = float((weights * mask).sum() / total) if total > 0 else 0.0
    chance = float(mask.mean())
    # twice chance, or half-way to all of it where the target fills most of the view
    needed = min(MASS_OVER_CHANCE * chance, (1.0 + chance) / 2.0)
    return {"mass_in_mask": mass, "mask_share": chance, "on_target": float(mass >= needed)}


def episode_grounding(gazes: Sequence[Gaze | None], observations: Sequence[dict]) -> dict | None:
    """Each figure of :func:`step_grounding` averaged over the episode's steps with a gaze and
    the target in view, the kind of gaze, those steps' count and whether the target was lost;
    ``None`` when the policy says nothing of where it looked (the relative baseline) or the
    target was never in view at a step with a gaze."""
    steps = [
        step_grounding(gaze, obs[keys.TARGET_MASK], obs[keys.TARGET_PIXEL])
        for gaze, obs in zip(gazes, observations, strict=True)
        if gaze is not None and obs[keys.TARGET_MASK].any()
    ]
    kinds = {g.kind for g in gazes if g is not None}
    if not kinds or not steps:
        return None
    summary: dict = {"kind": kinds.pop(), "steps": len(steps)}
    for name in steps[0]:
        summary[name] = float(np.mean([s[name] for s in steps]))
    on_target = summary.pop("on_target")
    summary["on_target_share"] = on_target
    summary["lost_target"] = on_target < LOST_BELOW
    return summary


def grounding_summary(episodes: Sequence[dict | None], successes: Sequence[bool]) -> dict | None:
    """The evaluation's grounding: the mean of each episode figure, and the success rate of
    the episodes that kept the target against those that lost it (does losing the target
    predict failure?), each with its episode count."""
    pairs = [(g, s) for g, s in zip(episodes, successes, strict=True) if g is not None]
    if not pairs:
        return None
    figures = sorted({k for g, _ in pairs for k, v in g.items() if isinstance(v, float)})
    summary: dict = {"kind": pairs[0][0]["kind"], "episodes": len(pairs)}
    summary.update({k: float(np.mean([g[k] for g, _ in pairs if k in g])) for k in figures})
    for name, lost in (("kept_target", False), ("lost_target", True)):
        group = [s for g, s in pairs if g["lost_target"] == lost]
        summary[name] = {"episodes": len(group), "successes": int(sum(group))}
    return summary
