"""The policy protocol: what closed-loop rollouts need of a controller (no torch here)."""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """A controller: ``reset()`` at the start of an episode, then ``act(obs)`` every step.

    ``obs`` is a raw simulator observation (:mod:`lit_attention.keys`: uint8 image, target
    pixel, relative pose); the returned action is ``[v(3), r(3)]`` in the world frame.
    """

    def reset(self) -> None: ...

    def act(self, observation: dict[str, Any]) -> np.ndarray: ...


@dataclass(frozen=True)
class Gaze:
    """Where a policy looked at one step: the window it read (``box``, ``(x0, y0, x1, y1)`` in
    the observation's image pixels), the attention map it weighted the image with
    (``attention``, ``(h, w)``; ``threshold``: for a mask, the level above which a region
    counts as attended), the keypoints it acted on (``keypoints``, ``(k, 2)`` image pixels),
    or, for a network without any of these, its input-gradient saliency (``attention`` with
    ``saliency`` true: where the action is sensitive to the image, not a map it computed)."""

    box: np.ndarray | None = None
    attention: np.ndarray | None = None
    threshold: float | None = None
    keypoints: np.ndarray | None = None
    saliency: bool = False

    @property
    def kind(self) -> str:
        """``window``, ``keypoints``, ``saliency`` or ``attention``: how grounding reads it."""
        if self.box is not None:
            return "window"
        if self.keypoints is not None:
            return "keypoints"
        return "saliency" if self.saliency else "attention"


def acted_gazes(gazes: Sequence[Gaze], observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
    """The gazes a policy kept at each ``act`` of its episode, one per observation in order,
    ``None`` for the observations it did not act on (the last, after the final action)."""
    shown: list[Gaze | None] = list(gazes[: len(observations)])
    return [*shown, *[None] * (len(observations) - len(shown))]


@runtime_checkable
class ShowsGaze(Protocol):
    """A policy that can say where it looked: the rollout frames, the films and the
    TensorBoard animations draw it."""

    def gazes(self, observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
        """Where the policy looked at each observation of the episode it has just run
        (``None`` for an observation where it read the whole image, or did not act)."""
        ...


TRUSTED_PACKAGES = ("lit_attention", "datamodules", "callbacks", "lightning", "torch")
"""The only packages whose classes a checkpoint, a rollout worker or a config may name:
importing a module runs its code, so a file from elsewhere must not choose one."""


def is_trusted(path: str) -> bool:
    """Whether a qualified class name lies in one of :data:`TRUSTED_PACKAGES`."""
    return path.split(".", 1)[0] in TRUSTED_PACKAGES


def qualified_name(cls: type) -> str:
    """``module.Class``: how checkpoints and rollout workers name a policy class."""
    return f"{cls.__module__}.{cls.__qualname__}"


MOVED_CLASSES = {
    "lit_attention.models.keypoints.HeuristicCropPolicy": (
        "lit_attention.models.heuristic_crop.HeuristicCropPolicy"
    ),
}
"""Where classes that checkpoints name have moved: older checkpoints keep loading."""


def current_name(path: str) -> str:
    """A stored class name as the code spells it today (:data:`MOVED_CLASSES`)."""
    return MOVED_CLASSES.get(path, path)


def import_class(path: str) -> type:
    """The class a :func:`qualified_name` names, from a trusted package only."""
    if not is_trusted(path):
        raise ValueError(
            f"class {path!r} is not part of {', '.join(TRUSTED_PACKAGES)}; refused, since "
            "importing it would run code from outside the project"
        )
    module_name, _, class_name = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError):
        raise ValueError(f"class {path!r} does not exist") from None
