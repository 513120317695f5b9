"""Soft attention over a CNN's feature locations, recurrent (Soft Context and Soft Mask, thesis
section 7.2; original code section 3): a CNN gives ``d`` features at each of ``H' x W'``
locations; the scores ``s_i = w . ReLU(W_v v_i + W_h h_{t-1}) + b`` become weights by a
softmax over the locations (context: ``z = sum_i a_i v_i``) or an element-wise sigmoid (mask:
``z = flatten(a * V)``); ``h_t = LSTM(z, h_{t-1})`` with ``h_0 = 0`` and the action is
``MLP(z)``."""

from __future__ import annotations

import torch
from torch import nn

from lit_attention.nn.backbone import MLPHead
from lit_attention.nn.recurrent import AttentionMode, LSTMState, per_frame

SOFT_CONV_CHANNELS = (64, 64)  # conv 5 s2 (64) -> 7 s2 (64) -> 5 s2 (d), no padding (original)


SOFT_CONV_KERNELS = (5, 7, 5)


SOFT_CONV_STRIDE = 2


SOFT_CONTEXT_HIDDEN = 512  # d of Soft Context (thesis table 7.1)


SOFT_MASK_HIDDEN = 85  # d of Soft Mask: about the capacity of Soft Context (thesis table 7.1)


class SoftAttentionCNN(nn.Module):
    """Conv 5x5 s2 (64), 7x7 s2 (64), 5x5 s2 (``d``), no padding, each BatchNorm + ReLU:
    ``(N, C, 96, 128) -> (N, d, 8, 12)``."""

    def __init__(self, in_channels: int, hidden: int, channels_last: bool = True):
        super().__init__()
        layers: list[nn.Module] = []
        previous = in_channels
        for out, kernel in zip((*SOFT_CONV_CHANNELS, hidden), SOFT_CONV_KERNELS, strict=True):
            layers += [nn.Conv2d(previous, out, kernel, SOFT_CONV_STRIDE), nn.BatchNorm2d(out),
                       nn.ReLU()]  # fmt: skip
            previous = out
        self.convs = nn.Sequential(*layers)
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.convs.to(memory_format=self.memory_format)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.convs(images.contiguous(memory_format=self.memory_format))


def soft_map_size(width: int, height: int) -> tuple[int, int]:
    """``(W', H')`` of :class:`SoftAttentionCNN`'s output for a ``width x height`` input."""
    for kernel in SOFT_CONV_KERNELS:
        width = (width - kernel) // SOFT_CONV_STRIDE + 1
        height = (height - kernel) // SOFT_CONV_STRIDE + 1
    return width, height


class AdditiveAttention(nn.Module):
    """Scores ``s_i = w . ReLU(W_v v_i + W_h h) + b`` of ``L`` locations: ``(B, L, d)`` and
    ``(B, d)`` to ``(B, L)``."""

    def __init__(self, dim: int):
        super().__init__()
        self.values = nn.Linear(dim, dim)
        self.state = nn.Linear(dim, dim)
        self.score = nn.Linear(dim, 1)

    def forward(self, features: torch.Tensor, hidden: torch.Tensor) -> torch.Tensor:
        mixed = self.values(features) + self.state(hidden)[:, None, :]
        return self.score(torch.relu(mixed)).squeeze(-1)


class SoftAttentionNet(nn.Module):
    """Soft Context (``mode="context"``) or Soft Mask (``mode="mask"``) attention.

    ``forward(images (B, T, C, H, W), state=None, mask=None) -> (actions (B, T, 6), weights
    (B, T, H', W'), state)``: the CNN runs on all ``B * T`` frames at once (with ``mask (B,
    T)``, on the real ones only), then the attention and the LSTM step through time.
    ``state`` carries ``(h, c)`` between calls (``None``: zeros).
    """

    def __init__(
        self,
        mode: AttentionMode,
        hidden: int,
        in_channels: int = 5,
        width: int = 128,
        height: int = 96,
        channels_last: bool = True,
    ):
        super().__init__()
        if mode not in ("context", "mask"):
            raise ValueError(f"attention mode {mode!r} is not one of context, mask")
        self.mode = mode
        self.hidden = hidden
        self.map_size = soft_map_size(width, height)
        if min(self.map_size) < 1:
            raise ValueError(f"input {width}x{height} is too small for the attention CNN")
        locations = self.map_size[0] * self.map_size[1]
        self.cnn = SoftAttentionCNN(in_channels, hidden, channels_last)
        self.attention = AdditiveAttention(hidden)
        latent = hidden if mode == "context" else hidden * locations
        self.lstm = nn.LSTMCell(latent, hidden)
        self.head = MLPHead(latent)

    def initial_state(self, batch: int, device: torch.device) -> LSTMState:
        zeros = torch.zeros(batch, self.hidden, device=device)
        return zeros, zeros.clone()

    def forward(
        self, images: torch.Tensor, state: LSTMState | None = None, mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        batch, steps = images.shape[:2]
        maps = per_frame(self.cnn, images, mask)  # (B, T, d, H', W')
        values = maps.flatten(3).transpose(2, 3)  # (B, T, L, d)
        h, c = self.initial_state(batch, images.device) if state is None else state
        latents, weights = [], []
        # unbind, not values[:, t]: each indexing's backward would write a zero gradient the
        # size of all T frames (27% of a Soft Context training step on one CPU thread)
        for frame in values.unbind(1):  # (B, L, d)
            scores = self.attention(frame, h.to(values.dtype)).float()
            if self.mode == "context":
                weight = torch.softmax(scores, dim=-1)
                latent = (weight[..., None] * frame.float()).sum(dim=1)
            else:
                weight = torch.sigmoid(scores)
                latent = (weight[..., None] * frame.float()).flatten(1)
            h, c = self.lstm(latent.to(values.dtype), (h, c))
            latents.append(latent)
            weights.append(weight)
        latent = torch.stack(latents, dim=1)  # (B, T, latent)
        actions = self.head(latent.flatten(0, 1).to(values.dtype)).unflatten(0, (batch, steps))
        width, height = self.map_size
        attention = torch.stack(weights, dim=1).unflatten(-1, (height, width))
        return actions, attention, (h, c)
