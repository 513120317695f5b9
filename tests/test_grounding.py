"""Grounding metrics: where a policy looked against the target's pixel mask, per step and per
episode, for every kind of gaze (window, attention map, saliency, keypoints)."""

from __future__ import annotations

import numpy as np
import pytest

from lit_attention import keys
from lit_attention.eval.grounding import episode_grounding, grounding_summary, step_grounding
from lit_attention.models.baselines import FullImagePolicy
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.models.keypoints import KeypointPolicy
from lit_attention.policy import Gaze


def _mask(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    mask = np.zeros((96, 128), bool)
    mask[y0:y1, x0:x1] = True
    return mask


def _observation(mask: np.ndarray, seed: int = 0) -> dict:
    rows, cols = np.nonzero(mask)
    image = np.random.default_rng(seed).integers(0, 256, (96, 128, 3), dtype=np.uint8)
    pixel = np.array([cols.mean() + 0.5, rows.mean() + 0.5], np.float32)
    return {keys.IMAGE: image, keys.TARGET_PIXEL: pixel, keys.TARGET_MASK: mask,
            keys.RELATIVE_POSE: np.zeros(6, np.float32)}  # fmt: skip


def test_a_window_counts_the_share_of_the_target_inside_it():
    mask = _mask(40, 40, 50, 50)  # 100 target pixels
    half = step_grounding(Gaze(box=np.array([45, 30, 77, 54])), mask, np.array([45.0, 45.0]))
    assert half["mask_in_window"] == pytest.approx(0.5) and half["on_target"] == 1.0
    assert half["centre_distance_px"] == pytest.approx(np.hypot(61 - 45, 42 - 45))
    away = step_grounding(Gaze(box=np.array([90, 0, 122, 24])), mask, np.array([45.0, 45.0]))
    assert away["mask_in_window"] == 0.0 and away["on_target"] == 0.0


def test_an_attention_map_is_judged_against_an_even_spread():
    mask = _mask(0, 0, 64, 48)  # a quarter of the image
    even = step_grounding(Gaze(attention=np.ones((8, 12))), mask, np.zeros(2))
    assert even["mass_in_mask"] == pytest.approx(0.25) and even["mask_share"] == 0.25
    assert even["on_target"] == 0.0  # what chance puts there is not attention
    focused = np.zeros((8, 12))
    focused[:4, :6] = 1.0
    assert step_grounding(Gaze(attention=focused), mask, np.zeros(2))["on_target"] == 1.0


def test_keypoints_are_judged_by_the_nearest_one_to_the_target():
    mask = _mask(40, 40, 50, 50)
    points = np.array([[100.0, 10.0], [52.0, 45.0]])  # the second 3 px right of the mask
    figures = step_grounding(Gaze(keypoints=points), mask, np.zeros(2))
    assert figures["keypoint_distance_px"] == pytest.approx(3.0, abs=0.5)
    assert figures["on_target"] == 1.0


def test_an_episode_counts_only_steps_with_the_target_in_view_and_says_when_it_was_lost():
    mask, empty = _mask(40, 40, 50, 50), np.zeros((96, 128), bool)
    on, off = Gaze(box=np.array([29, 33, 61, 57])), Gaze(box=np.array([90, 0, 122, 24]))
    observations = [_observation(mask), _observation(mask), {**_observation(mask),
                    keys.TARGET_MASK: empty}, _observation(mask)]  # fmt: skip
    episode = episode_grounding([on, off, on, None], observations)
    assert episode["kind"] == "window" and episode["steps"] == 2
    assert episode["on_target_share"] == 0.5 and not episode["lost_target"]
    lost = episode_grounding([off, off, off, None], observations)
    assert lost["lost_target"] and lost["on_target_share"] == 0.0
    assert episode_grounding([None] * 4, observations) is None  # it said nothing
    summary = grounding_summary([episode, lost, None], [True, False, True])
    assert summary["episodes"] == 2
    assert summary["kept_target"] == {"episodes": 1, "successes": 1}
    assert summary["lost_target"] == {"episodes": 1, "successes": 0}


def test_every_family_says_where_it_looked_for_grounding(tiny_dsae):
    mask = _mask(60, 44, 68, 52)
    observations = [_observation(mask, seed) for seed in range(3)]
    crop = HardAttentionPolicy(32, 24, "coord")
    crop_gazes = crop.grounding_gazes(observations)
    assert {g.kind for g in crop_gazes} == {"window"}
    full = FullImagePolicy(128, 96)
    for obs in observations[:-1]:
        full.act(obs)
    saliency = full.grounding_gazes(observations)
    assert [g is None for g in saliency] == [False, False, True]  # the last one was not acted on
    assert saliency[0].kind == "saliency" and saliency[0].attention.shape == (96, 128)
    assert (saliency[0].attention >= 0).all() and saliency[0].attention.sum() > 0
    keypoints = KeypointPolicy(str(tiny_dsae))
    keypoints.reset()
    for obs in observations[:-1]:
        keypoints.act(obs)
    points = keypoints.grounding_gazes(observations)
    assert points[0].kind == "keypoints" and points[-1] is None
    assert points[0].keypoints.shape[1] == 2
    assert ((points[0].keypoints >= 0) & (points[0].keypoints <= 128)).all()


def test_an_episode_that_never_saw_the_target_says_nothing_and_a_close_target_can_be_attended():
    empty = np.zeros((96, 128), bool)
    unseen = [{**_observation(_mask(40, 40, 50, 50)), keys.TARGET_MASK: empty}] * 2
    assert episode_grounding([Gaze(box=np.array([0, 0, 32, 24]))] * 2, unseen) is None
    close = _mask(0, 0, 128, 72)  # three quarters of the view: twice chance is out of reach
    focused = np.zeros((8, 12))
    focused[:6] = 1.0
    figures = step_grounding(Gaze(attention=focused), close, np.zeros(2))
    assert figures["mass_in_mask"] > 0.95 and figures["on_target"] == 1.0
