"""The CNN + MLP shared by the full-image baselines and every hard-attention network.

Architecture (thesis section 5.2.2, original code section 3): conv 5x5 s2 p1 (64) - BN - ReLU,
conv 7x7 s2 p1 (32) - BN - ReLU, conv 5x5 s2 p1 (16) - BN - ReLU, flatten, MLP 64 - 64 - 6.
Parameter counts match thesis table 9.6 (266K for the full 128x96 image, for example).
"""

from __future__ import annotations

import torch
from torch import nn

CONV_CHANNELS = (64, 32, 16)  # thesis section 5.2.2
CONV_KERNELS = (5, 7, 5)
CONV_STRIDE = 2
CONV_PADDING = 1
HIDDEN = 64  # both MLP hidden layers (thesis figure 5.3)
ACTION_DIM = 6


def conv_output_size(
    size: int, kernel: int, stride: int = CONV_STRIDE, padding: int = CONV_PADDING
):
    return (size + 2 * padding - kernel) // stride + 1


class ConvEncoder(nn.Module):
    """The three-layer batch-normalised CNN, flattened.

    ``tile_channels`` extra channels can be concatenated to conv2's output before its
    BatchNorm (the Tile encoding: BN2 then has ``32 + tile_channels`` channels).
    ``channels_last`` keeps the convolution weights and their inputs in channels-last memory
    format, which oneDNN convolves faster on the CPU (``bench/train.py``); the numbers computed
    are the same.
    """

    def __init__(
        self,
        in_channels: int,
        width: int,
        height: int,
        tile_channels: int = 0,
        channels_last: bool = True,
    ):
        super().__init__()
        c1, c2, c3 = CONV_CHANNELS
        k1, k2, k3 = CONV_KERNELS
        self.conv1 = nn.Conv2d(in_channels, c1, k1, CONV_STRIDE, CONV_PADDING)
        self.bn1 = nn.BatchNorm2d(c1)
        self.conv2 = nn.Conv2d(c1, c2, k2, CONV_STRIDE, CONV_PADDING)
        self.bn2 = nn.BatchNorm2d(c2 + tile_channels)
        self.conv3 = nn.Conv2d(c2 + tile_channels, c3, k3, CONV_STRIDE, CONV_PADDING)
        self.bn3 = nn.BatchNorm2d(c3)
        self.tile_channels = tile_channels
        w, h = width, height
        widths = []
        for kernel in CONV_KERNELS:
            w, h = conv_output_size(w, kernel), conv_output_size(h, kernel)
            widths.append(w)
        if w < 1 or h < 1:
            raise ValueError(f"input {width}x{height} is too small for the CNN")
        # torch 2.13's CPU bf16 convolution returns garbage (often NaN) when its output is one
        # column wide (5x5, stride 2, padding 1: windows 19-26 pixels wide reach conv3 so);
        # such a layer runs in fp32 (docs/performance.md)
        self.fp32_layers = tuple(width == 1 for width in widths)
        self.conv2_size = (
            conv_output_size(conv_output_size(height, k1), k2),
            conv_output_size(conv_output_size(width, k1), k2),
        )
        self.output_dim = c3 * w * h
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.to(memory_format=self.memory_format)

    def _conv(self, index: int, x: torch.Tensor) -> torch.Tensor:
        conv = (self.conv1, self.conv2, self.conv3)[index]
        if not self.fp32_layers[index]:
            return conv(x)
        with torch.autocast(x.device.type, enabled=False):
            return conv(x.float())

    def forward(self, x: torch.Tensor, tile: torch.Tensor | None = None) -> torch.Tensor:
        x = self._conv(0, x.contiguous(memory_format=self.memory_format))
        x = self._conv(1, torch.relu(self.bn1(x)))
        if self.tile_channels:
            if tile is None:
                raise ValueError("this encoder expects tile maps after conv2")
            x = torch.cat([x, tile.to(x.dtype)], dim=1)
        x = torch.relu(self.bn2(x))
        x = torch.relu(self.bn3(self._conv(2, x)))
        return x.flatten(1)


class MLPHead(nn.Module):
    """MLP ``in -> 64 -> 64 -> 6`` with ReLU.

    With ``side_dim > 0`` the first hidden layer is ``64 - side_dim`` wide and the side input
    is concatenated to its output before the second layer (V1: 62 + 2 raw pixels; V2: 60 + 4
    normalised corners; original code section 3).
    """

    def __init__(
        self, in_dim: int, side_dim: int = 0, hidden: int = HIDDEN, out_dim: int = ACTION_DIM
    ):
        super().__init__()
        self.fc1 = nn.Linear(in_dim, hidden - side_dim)
        self.fc2 = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, out_dim)
        self.side_dim = side_dim

    def forward(self, x: torch.Tensor, side: torch.Tensor | None = None) -> torch.Tensor:
        x = torch.relu(self.fc1(x))
        if self.side_dim:
            if side is None:
                raise ValueError("this head expects a side input after its first layer")
            x = torch.cat([x, side], dim=1)
        x = torch.relu(self.fc2(x))
        return self.out(x)


class ConvPolicyNet(nn.Module):
    """CNN + MLP from an image tensor (and optional tile maps / side input) to an action."""

    def __init__(
        self,
        in_channels: int,
        width: int,
        height: int,
        side_dim: int = 0,
        tile_channels: int = 0,
        channels_last: bool = True,
    ):
        super().__init__()
        self.encoder = ConvEncoder(in_channels, width, height, tile_channels, channels_last)
        self.head = MLPHead(self.encoder.output_dim, side_dim)

    def forward(
        self, x: torch.Tensor, side: torch.Tensor | None = None, tile: torch.Tensor | None = None
    ) -> torch.Tensor:
        return self.head(self.encoder(x, tile), side)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
