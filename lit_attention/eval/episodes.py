"""Which episodes a policy runs: the dataset's test trajectories (optionally with other
distractors), fresh ones from a seed of their own, or validation episodes; and the checks that
keep those seeds apart from the dataset's and a policy on frames rendered like its own."""

from __future__ import annotations

from dataclasses import replace

from lit_attention.data.aggregate import added_rounds
from lit_attention.data.cache import Dataset, with_render_defaults
from lit_attention.sim.layout import episode_rng
from lit_attention.sim.scenes import EpisodeSpec

TEST_DISTRACTORS = ("dataset", "none", "scene", "random")
"""``dataset``: the episodes' own distractors; ``none``: no distractors (the same start
offsets); ``scene``: the scene's fixed distractors placed afresh; ``random``: the episodes'
distractors plus three random ones each (disc insertion: four random ones instead of its own;
it refuses ``scene``)."""


VALIDATION_SEED = 7
"""Seed of the validation episodes (the dataset's are 0 for demonstrations, 2019 for tests).
``evaluate --test-seed 7`` may draw them on purpose: to score checkpoints where they were
selected."""
_INJECTION_SEED_OFFSET = 1_000_003  # keeps injected distractors independent of the episodes


def check_render_settings(trained_on: dict | None, dataset: Dataset) -> None:
    """Refuse to evaluate a policy on frames rendered unlike its training frames
    (``trained_on``: the render settings its checkpoint recorded; ``None`` skips the check)."""
    if trained_on is None:
        return
    # What the checkpoint recorded is compared (a setting recorded since then as it was before)
    trained_on, here = with_render_defaults(trained_on), dataset.render_settings
    differences = [
        f"{part}.{key} {value!r} in training, {here.get(part, {}).get(key)!r} here"
        for part, settings in trained_on.items()
        for key, value in settings.items()
        if here.get(part, {}).get(key) != value
    ]
    if not differences:
        return
    raise ValueError(
        f"{dataset.root} is rendered differently from the policy's training data "
        f"({'; '.join(differences)}); evaluate on a dataset generated with the same settings"
    )


def check_task(trained_task: dict | None, dataset: Dataset) -> None:
    """Refuse to evaluate a policy on another task than its training data's (a reaching
    policy on disc insertion would run, and score nothing); ``None`` skips the check."""
    kind = (trained_task or {}).get("kind")
    if kind is not None and kind != dataset.task.kind:
        raise ValueError(
            f"the policy was trained on the {kind} task but {dataset.root} holds the "
            f"{dataset.task.kind} task; evaluate it on a dataset of its own task"
        )


_SEED_ROLES = {"seed": "demonstration", "test_seed": "test"}


def check_seed_apart(dataset: Dataset, seed: int, role: str, others=tuple(_SEED_ROLES)) -> None:
    """Refuse a seed for fresh ``role`` episodes that equals the dataset's demonstration or
    test seed, or the seed of a DAgger round that added demonstrations to it: the same seed
    draws the same episodes."""
    generator = dataset.manifest["generator"]
    for key in others:
        if seed == generator[key]:
            raise ValueError(
                f"the {role} seed {seed} is the dataset's {_SEED_ROLES[key]} seed, so its "
                f"episodes would be the {_SEED_ROLES[key]} episodes; choose another seed"
            )
    if seed in {int(round_["seed"]) for round_ in added_rounds(dataset.manifest)}:
        raise ValueError(
            f"the {role} seed {seed} drew the episodes that DAgger added to the training "
            f"demonstrations of {dataset.root}; choose another seed"
        )


def draw_episodes(dataset: Dataset, count: int, seed: int, first: int = 0) -> list[EpisodeSpec]:
    """``count`` fresh episodes from ``seed`` with the dataset's scene and distractor mode,
    episodes ``first`` .. ``first + count - 1`` of that seed's sequence."""
    task, mode = dataset.task, dataset.manifest["generator"]["distractors"]
    return [task.sample_episode(mode, episode_rng(seed, j)) for j in range(first, first + count)]


def validation_episodes(dataset: Dataset, count: int, seed: int) -> list[EpisodeSpec]:
    """Held-out validation episodes for closed-loop checkpoint selection during training:
    drawn from their own seed, never the demonstrations' or the test trajectories'."""
    if count < 1:
        raise ValueError(f"validation episodes must be at least 1, got {count}")
    check_seed_apart(dataset, seed, "validation")
    return draw_episodes(dataset, count, seed)


def test_episodes(
    dataset: Dataset,
    trajectories: int | None = None,
    test_distractors: str = "dataset",
    test_seed: int | None = None,
) -> list[EpisodeSpec]:
    """The episodes to evaluate on.

    By default the dataset's stored test trajectories; ``test_seed`` draws fresh ones (with
    the dataset's distractor mode); ``trajectories`` keeps the first N; ``test_distractors``
    then changes their distractors (see :data:`TEST_DISTRACTORS`).
    """
    if test_distractors not in TEST_DISTRACTORS:
        raise ValueError(
            f"unknown test distractors {test_distractors!r}; "
            f"choose one of {', '.join(TEST_DISTRACTORS)}"
        )
    stored = dataset.test_trajectories
    if trajectories is None and not stored:
        raise ValueError(
            f"the dataset {dataset.root} stores no test trajectories (generated with "
            "--test-trajectories 0); pass --trajectories N --test-seed S to draw fresh ones"
        )
    count = len(stored) if trajectories is None else trajectories
    if count < 1:
        raise ValueError(f"trajectories must be at least 1, got {count}")
    if test_seed is None:
        if count > len(stored):
            raise ValueError(
                f"the dataset stores {len(stored)} test trajectories, {count} were asked for; "
                "pass --test-seed to draw new ones"
            )
        specs, seed = list(stored[:count]), int(dataset.manifest["generator"]["test_seed"])
    else:
        check_seed_apart(dataset, test_seed, "test", ("seed",))
        specs, seed = draw_episodes(dataset, count, test_seed), test_seed
    if test_distractors == "dataset":
        return specs
    if test_distractors == "none":
        return [replace(s, distractors=()) for s in specs]
    task = dataset.task
    rngs = [episode_rng(seed + _INJECTION_SEED_OFFSET, j) for j in range(count)]
    return [
        task.with_test_distractors(s, test_distractors, rng)
        for s, rng in zip(specs, rngs, strict=True)
    ]
