"""The policy protocol: what closed-loop rollouts need of a controller (no torch here)."""

from __future__ import annotations

import importlib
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


def qualified_name(cls: type) -> str:
    """``module.Class``: how checkpoints and rollout workers name a policy class."""
    return f"{cls.__module__}.{cls.__qualname__}"


def import_class(path: str) -> type:
    """The class a :func:`qualified_name` names."""
    module_name, _, class_name = path.rpartition(".")
    return getattr(importlib.import_module(module_name), class_name)
