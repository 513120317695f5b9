"""How a policy travels to a rollout worker: a *snapshot* that rebuilds it there. A policy's
own ``snapshot()`` if it has one, else class path, hyperparameters and weights for a module,
else the pickled object."""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any, Protocol

from lit_attention.policy import Policy, import_class, qualified_name


# --- policies across processes ------------------------------------------------------------
class PolicySnapshot(Protocol):
    """What travels to a rollout worker: anything picklable that rebuilds the policy there."""

    def build(self) -> Policy: ...


@dataclass(frozen=True)
class ModuleSnapshot:
    """A torch module policy as class path, init kwargs and its weights, serialised.

    The weights travel as ``torch.save`` bytes, not tensors: multiprocessing pickles tensors
    through shared memory, and after that the training process's own steps ran at half speed
    (measured: 150 CoordConv 32x24 steps took 2.2 s instead of 1.1 s with the pool idle).
    """

    class_path: str
    init_kwargs: dict
    weights: bytes

    @classmethod
    def of(cls, policy: Any) -> ModuleSnapshot:
        import torch

        buffer = io.BytesIO()
        torch.save({k: v.detach().cpu() for k, v in policy.state_dict().items()}, buffer)
        # LightningCLI records private keys such as ``_class_path`` beside the init kwargs.
        kwargs = {k: v for k, v in policy.hparams.items() if not k.startswith("_")}
        return cls(qualified_name(type(policy)), kwargs, buffer.getvalue())

    def build(self) -> Policy:
        import torch

        policy = import_class(self.class_path)(**self.init_kwargs)
        state = torch.load(io.BytesIO(self.weights), map_location="cpu", weights_only=True)
        policy.load_state_dict(state)
        return policy.eval()


@dataclass(frozen=True)
class PickledPolicy:
    """A plain-Python policy, sent as itself."""

    policy: Any

    def build(self) -> Policy:
        return self.policy


def snapshot_of(policy: Any) -> PolicySnapshot:
    """The policy's own ``snapshot()``; a module's class, hyperparameters and weights; or the
    object itself."""
    if callable(getattr(policy, "snapshot", None)):
        return policy.snapshot()
    if hasattr(policy, "hparams") and callable(getattr(policy, "state_dict", None)):
        return ModuleSnapshot.of(policy)
    return PickledPolicy(policy)
