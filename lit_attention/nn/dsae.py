"""Deep spatial autoencoder parts (thesis chapter 6; original code section 3).

The encoder turns a 128x96 image into ``keypoints`` feature maps, and the spatial soft-argmax
turns each map into the expected image position of its activation: ``keypoints`` (x, y)
pairs in ``[-1, 1]``, x across the width and y down the height. The decoder reconstructs a
32x24 grayscale image from those numbers alone; the action head predicts the expert action.
"""

from __future__ import annotations

import torch
from torch import nn

from lit_attention.nn.backbone import ACTION_DIM, HIDDEN

DSAE_KEYPOINTS = 64  # original code: 64 features, 128 numbers
DSAE_KERNELS = (7, 5, 5)  # conv 7x7 s2, 5x5 s1, 5x5 s1, no padding (original code)
DSAE_STRIDES = (2, 1, 1)
RECONSTRUCTION_SIZE = (32, 24)  # grayscale width x height the decoder reconstructs
SOFTMAX_TEMPERATURE = 1.0  # initial soft-argmax temperature, learnt from there (original code)


class SpatialSoftArgmax(nn.Module):
    """Per channel, ``softmax(features / temperature)`` over the positions, then the expected
    (x, y): ``(B, C, H, W) -> (B, C, 2)`` in ``[-1, 1]``. The temperature is learnt (init 1).

    Computed in fp32 even under bf16 autocast: a softmax over 2,000 positions in bf16 loses
    the sub-pixel precision that the keypoints are for.
    """

    def __init__(self, temperature: float = SOFTMAX_TEMPERATURE):
        super().__init__()
        if temperature <= 0:
            raise ValueError(f"the soft-argmax temperature must be positive, got {temperature}")
        self.temperature = nn.Parameter(torch.tensor(float(temperature)))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = features.shape
        with torch.autocast(features.device.type, enabled=False):
            logits = features.float().reshape(batch, channels, height * width)
            weights = torch.softmax(logits / self.temperature.float(), dim=-1)
            weights = weights.reshape(batch, channels, height, width)
            xs = torch.linspace(-1.0, 1.0, width, device=features.device)
            ys = torch.linspace(-1.0, 1.0, height, device=features.device)
            x = (weights.sum(dim=2) * xs).sum(dim=-1)
            y = (weights.sum(dim=3) * ys).sum(dim=-1)
        return torch.stack([x, y], dim=-1)


class DSAEEncoder(nn.Module):
    """Conv 7x7 s2, 5x5 s1, 5x5 s1 (no padding), each BatchNorm + ReLU, with channels
    ``(4k, 2k, k)`` for ``k`` keypoints (256, 128, 64 for 64), then the spatial soft-argmax
    starting from ``temperature``. Returns ``(B, 2k)``: x0, y0, x1, y1, ...
    """

    def __init__(
        self,
        keypoints: int = DSAE_KEYPOINTS,
        in_channels: int = 3,
        channels_last: bool = True,
        temperature: float = SOFTMAX_TEMPERATURE,
    ):
        super().__init__()
        if keypoints < 1:
            raise ValueError(f"keypoints must be at least 1, got {keypoints}")
        channels = (4 * keypoints, 2 * keypoints, keypoints)
        layers: list[nn.Module] = []
        previous = in_channels
        for out, kernel, stride in zip(channels, DSAE_KERNELS, DSAE_STRIDES, strict=True):
            layers += [nn.Conv2d(previous, out, kernel, stride), nn.BatchNorm2d(out), nn.ReLU()]
            previous = out
        self.convs = nn.Sequential(*layers)
        self.softargmax = SpatialSoftArgmax(temperature)
        self.keypoints = keypoints
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.convs.to(memory_format=self.memory_format)

    @property
    def latent_dim(self) -> int:
        return 2 * self.keypoints

    def feature_maps(self, images: torch.Tensor) -> torch.Tensor:
        return self.convs(images.contiguous(memory_format=self.memory_format))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.softargmax(self.feature_maps(images)).flatten(1)


class DSAEDecoder(nn.Module):
    """One linear layer from the ``2k`` keypoint numbers to a 32x24 grayscale image, tanh."""

    def __init__(self, latent_dim: int, size: tuple[int, int] = RECONSTRUCTION_SIZE):
        super().__init__()
        self.size = size
        self.linear = nn.Linear(latent_dim, size[0] * size[1])

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        width, height = self.size
        return torch.tanh(self.linear(latent)).reshape(-1, 1, height, width)


class ActionHead(nn.Module):
    """MLP from keypoints to an action: ``2k -> 64 -> 6`` (the DSAE's own head) or, with two
    hidden layers, ``2k -> 64 -> 64 -> 6`` (the keypoint controller)."""

    def __init__(self, latent_dim: int, hidden_layers: int = 1, hidden: int = HIDDEN):
        super().__init__()
        layers: list[nn.Module] = []
        previous = latent_dim
        for _ in range(hidden_layers):
            layers += [nn.Linear(previous, hidden), nn.ReLU()]
            previous = hidden
        layers.append(nn.Linear(previous, ACTION_DIM))
        self.mlp = nn.Sequential(*layers)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        return self.mlp(latent)


def map_size(size: int) -> int:
    """Side of the encoder's feature maps for an input side (128 -> 53, 96 -> 37)."""
    for kernel, stride in zip(DSAE_KERNELS, DSAE_STRIDES, strict=True):
        size = (size - kernel) // stride + 1
    return size


def _input_coordinate(index: float) -> float:
    """Input pixel coordinate of the centre of feature-map location ``index``."""
    for kernel, stride in zip(reversed(DSAE_KERNELS), reversed(DSAE_STRIDES), strict=True):
        index = stride * index + (kernel - 1) / 2
    return index + 0.5  # the centre of that pixel


def keypoint_pixels(latent: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """``(B, 2k)`` keypoints in ``[-1, 1]`` as ``(B, k, 2)`` pixel positions (x, y) in the
    encoder's ``width x height`` input image: -1 and 1 are the centres of the first and last
    feature-map locations' receptive fields (11.5 and 115.5 across 128 pixels)."""
    points = latent.reshape(len(latent), -1, 2)
    first = torch.tensor([_input_coordinate(0), _input_coordinate(0)], dtype=points.dtype,
                         device=points.device)  # fmt: skip
    last = torch.tensor(
        [_input_coordinate(map_size(width) - 1), _input_coordinate(map_size(height) - 1)],
        dtype=points.dtype, device=points.device,
    )  # fmt: skip
    return first + (points + 1.0) / 2.0 * (last - first)
