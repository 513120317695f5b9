"""``SoftAttentionPolicy``: recurrent soft attention, Soft Context and Soft Mask (thesis ch. 7).

The CoordConv 128x96 image goes through a CNN to ``d`` features at 8x12 locations; at every
step the LSTM's previous hidden state and the features score each location, and the scores
become a softmax distribution (Soft Context: the action comes from the weighted mean of the
features) or a sigmoid mask (Soft Mask: from all features, each scaled by its mask value).
``d`` is 512 for Soft Context and 85 for Soft Mask (thesis table 7.1). An optional entropy
penalty on the attention weights (weight 0 in the final runs) pushes them to be peaked.
Trained on whole demonstrations (``configs/soft_*.yaml``: a ``SequenceDataModule``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from lit_attention import keys
from lit_attention.models.base import LEARNING_RATE, RecurrentState, SequencePolicy
from lit_attention.nn.recurrent import AttentionMode
from lit_attention.nn.soft_attention import SOFT_CONTEXT_HIDDEN, SOFT_MASK_HIDDEN, SoftAttentionNet
from lit_attention.policy import Gaze, acted_gazes
from lit_attention.preprocess import BASE_SIZE, InputSpec

DEFAULT_HIDDEN = {"context": SOFT_CONTEXT_HIDDEN, "mask": SOFT_MASK_HIDDEN}
MASK_REGION = 0.5  # Soft Mask overlays outline the region above this (thesis fig. 7.3)


def attention_entropy(weights: torch.Tensor, mode: AttentionMode) -> torch.Tensor:
    """Entropy of each step's attention ``(N, H', W') -> (N,)``: of the softmax distribution
    (context) or the summed binary entropy of the mask's locations (mask)."""
    p = weights.flatten(1).float().clamp(1e-8, 1 - 1e-8)
    if mode == "context":
        return -(p * p.log()).sum(dim=1)
    return -(p * p.log() + (1 - p) * (1 - p).log()).sum(dim=1)


class SoftAttentionPolicy(SequencePolicy):
    """Soft Context or Soft Mask attention over CoordConv 128x96 frames.

    Args:
        mode: ``context`` (softmax, weighted mean) or ``mask`` (sigmoid, masked features).
        hidden: feature and LSTM width d (``None``: 512 for context, 85 for mask).
        entropy_weight: weight of the attention entropy penalty (0 in the final runs).
        lr: Adam learning rate (original code: 1e-4).
        weight_decay: AdamW weight decay. align_weight: alignment loss.
        channels_last: keep the CNN in channels-last memory format (faster on the CPU).
    """

    def __init__(
        self,
        mode: AttentionMode = "context",
        hidden: int | None = None,
        entropy_weight: float = 0.0,
        lr: float = LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
        channels_last: bool = True,
    ):
        super().__init__(lr, weight_decay, align_weight)
        if mode not in DEFAULT_HIDDEN:
            raise ValueError(f"attention mode {mode!r} is not one of context, mask")
        hidden = DEFAULT_HIDDEN[mode] if hidden is None else hidden
        if hidden < 1 or entropy_weight < 0:
            raise ValueError(f"hidden must be >= 1 and entropy_weight >= 0, got {hidden}, "
                             f"{entropy_weight}")  # fmt: skip
        self.save_hyperparameters()
        self.entropy_weight = entropy_weight
        self.input_spec = InputSpec("full", *BASE_SIZE, coord=True)
        self.net = SoftAttentionNet(mode, hidden, self.input_spec.channels, *BASE_SIZE,
                                    channels_last=channels_last)  # fmt: skip
        self.last_attention: torch.Tensor | None = None  # (B, T, 8, 12) of the latest run
        self.attention_maps: list[np.ndarray] = []  # (8, 12) of every act() this episode
        self.attention_threshold = MASK_REGION if mode == "mask" else None

    def run(
        self, inputs: torch.Tensor, state: RecurrentState, mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, RecurrentState]:
        actions, self.last_attention, state = self.net(inputs, state, mask)
        return actions, state

    def reset(self) -> None:
        super().reset()
        self.attention_maps = []

    def gazes(self, observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
        """The attention map of every ``act`` of the episode, in order (none after the last)."""
        shown = [Gaze(attention=m, threshold=self.attention_threshold) for m in self.attention_maps]
        return acted_gazes(shown, observations)

    def act(self, observation: dict[str, Any]) -> np.ndarray:
        """One step; the step's attention map is kept for the rollout overlays."""
        action = super().act(observation)
        self.attention_maps.append(self.last_attention[0, 0].float().cpu().numpy())
        return action

    def compute_loss(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        losses = super().compute_loss(batch)  # runs the net: last_attention is this batch's
        if self.entropy_weight == 0:
            return losses
        entropy = attention_entropy(self.last_attention[batch[keys.MASK]], self.net.mode).mean()
        losses["entropy"] = entropy
        losses["loss"] = losses["loss"] + self.entropy_weight * entropy
        return losses
