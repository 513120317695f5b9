"""What a test was, as the reports tell tests apart: its condition (the distractors, the scene
and the episode length it ran with) and the key of its episodes, so that two results pair
only where they rolled out the very same episodes."""

from __future__ import annotations

import hashlib

from lit_attention.eval.episodes import VALIDATION_SEED
from lit_attention.sim.task import REACHING

RANDOM_ADDED = "random, three more"
"""The test condition of ``--test-distractors random`` on reaching episodes that had random
distractors already: three more random ones, six in all (in no thesis table)."""
FRESH = "|fresh"  # in a test's key: the dataset's own condition, its distractors drawn anew
ON_VALIDATION = ", validation episodes"
"""Marks the condition of a test on the validation episodes' seed (``evaluate --test-seed 7``:
what a choice between runs is made on), so that it never fills a test cell."""


def condition_of(result: dict, tested: dict, trained: dict) -> tuple[str, str]:
    """The test's distractors as the tables name them, marked with the tested scene where it
    is not the training one and the episode length where ``--steps`` changed it; and
    :data:`FRESH` where the dataset's own condition was drawn anew (``scene`` on a dataset with
    the scene's distractors), so that such a test never pairs with the dataset's own."""
    setting, own = result.get("test_distractors", "dataset"), tested["distractors"]
    condition = own if setting == "dataset" else setting
    if setting == "random" and own == "random" and tested.get("task_kind", REACHING) == REACHING:
        condition = RANDOM_ADDED
    fresh = FRESH if setting in ("scene", "random") and condition == own else ""
    if tested["scene"] != trained["scene"]:
        condition += f" on {tested['scene']}"
    if result.get("test_seed") == VALIDATION_SEED:
        condition += ON_VALIDATION
    if perturbed(result):
        condition += f", perturbed: {perturbed(result)}"
    steps = result.get("steps")
    if steps is not None and steps != (result.get("tested_on") or {}).get("episode_steps", steps):
        condition += f", {steps} steps"
    return condition, fresh


def perturbed(result: dict) -> str | None:
    """``FACTOR STRENGTH`` of a test run under a perturbation (``robustness``), else None:
    such a test is a condition of its own, in no thesis table."""
    change = result.get("perturbation")
    return f"{change['factor']} {change['strength']}" if change else None


START_DECIMALS = 4  # 0.1 mm and 1e-4 rad: a start's identity, not its last float bits


def episodes_key(result: dict, scene: str, tested: str) -> str:
    """What the test episodes were, not where their dataset lay: the scene, the test seed and
    distractor mode, and every episode's start (its yaw and first distance to the target
    point), so that results read from copies of one dataset, or written on other machines,
    pair. A result whose episodes do not record their starts falls back to its dataset path."""
    episodes = result.get("episodes", [])
    if episodes and all("start_yaw" in e and e.get("distances") for e in episodes):
        starts = [
            (round(e["start_yaw"], START_DECIMALS), round(e["distances"][0], START_DECIMALS))
            for e in episodes
        ]
        where = hashlib.sha256(repr(starts).encode()).hexdigest()[:16]
    else:
        where = result["data"]
    return f"{scene}|{where}|{result.get('test_seed')}|{tested}"
