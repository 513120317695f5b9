"""Recurrent controllers' parts (thesis chapter 7; original code section 3).

Every network here maps a sequence of per-frame inputs ``(B, T, ...)`` to actions
``(B, T, 6)`` and can also advance one step at a time from a carried state, which is how a
policy runs in closed loop. Padding at the end of a sequence never reaches the real steps
before it: the recurrences only look back, and the frame-level CNNs see only the real frames
(:func:`per_frame`).

- :class:`RecurrentHead` (the recurrent baselines, thesis section 7.3.1): an LSTM over the
  frame features, and the MLP ``64 -> 64 -> 6`` on the features concatenated with the
  LSTM's hidden state, so the network may ignore the recurrence.
- the soft attention nets (Soft Context and Soft Mask) are in
  :mod:`lit_attention.nn.soft_attention`.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from lit_attention.nn.backbone import MLPHead

RECURRENT_BASELINE_HIDDEN = 16  # LSTM widths of the recurrent baselines (thesis table 7.1)
RECURRENT_FULL_HIDDEN = 64
RECURRENT_CROP_HIDDEN = 16

AttentionMode = Literal["context", "mask"]
LSTMState = tuple[torch.Tensor, torch.Tensor]


def per_frame(
    module: nn.Module, frames: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """``module`` on every frame of ``(B, T, ...)``: ``(B, T, ...)`` out. With ``mask (B, T)``
    it sees the real frames only, so that padding neither enters batch norm's statistics nor
    costs a forward pass; the padded steps' outputs are zeros."""
    if mask is None or bool(mask.all()):
        return module(frames.flatten(0, 1)).unflatten(0, frames.shape[:2])
    real = module(frames[mask])
    out = real.new_zeros((*frames.shape[:2], *real.shape[1:]))
    out[mask] = real
    return out


class RecurrentHead(nn.Module):
    """``LSTM(features) -> h``; action ``= MLP([features, h])``.

    ``forward(features (B, T, F), state=None) -> (actions (B, T, 6), state)``.
    """

    def __init__(self, feature_dim: int, hidden: int):
        super().__init__()
        self.lstm = nn.LSTM(feature_dim, hidden, batch_first=True)
        self.head = MLPHead(feature_dim + hidden)

    def forward(
        self, features: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[torch.Tensor, LSTMState]:
        hidden, state = self.lstm(features, state)
        both = torch.cat([features, hidden.to(features.dtype)], dim=-1)
        actions = self.head(both.flatten(0, 1)).unflatten(0, features.shape[:2])
        return actions, state
