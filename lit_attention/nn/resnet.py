"""Today's default visual encoder for behavioural cloning: a ResNet-18 trunk with a spatial
softmax, as robomimic's and LeRobot's image policies use it (robomimic ``ResNet18Conv`` +
``SpatialSoftmax``: the trunk without its pooling and classifier, a 1x1 convolution to 32
keypoint maps, and their expected positions). The architecture only, trained from scratch:
no pretrained weights can be fetched here. The keypoints go to the project's MLP head, as
every other family's features do.
"""

from __future__ import annotations

import torch
from torch import nn

from lit_attention.nn.backbone import MLPHead
from lit_attention.nn.dsae import SpatialSoftArgmax

RESNET18_BLOCKS = (2, 2, 2, 2)  # BasicBlocks per stage (He et al. 2016, ResNet-18)
RESNET18_WIDTHS = (64, 128, 256, 512)  # channels of the four stages
SPATIAL_KEYPOINTS = 32  # robomimic's SpatialSoftmax num_kp


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with batch norm and a residual connection (projected by a 1x1
    convolution where the stride or width changes)."""

    def __init__(self, channels_in: int, channels: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels_in, channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)
        self.shortcut = nn.Identity()
        if stride != 1 or channels_in != channels:
            self.shortcut = nn.Sequential(
                nn.Conv2d(channels_in, channels, 1, stride, bias=False), nn.BatchNorm2d(channels)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(self.bn2(self.conv2(out)) + self.shortcut(x))


class ResNet18Trunk(nn.Module):
    """ResNet-18 up to its last stage: ``(B, C, H, W) -> (B, 512, H/32, W/32)``."""

    def __init__(self, in_channels: int):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, RESNET18_WIDTHS[0], 7, 2, 3, bias=False),
            nn.BatchNorm2d(RESNET18_WIDTHS[0]), nn.ReLU(), nn.MaxPool2d(3, 2, 1),
        )  # fmt: skip
        stages, channels = [], RESNET18_WIDTHS[0]
        for index, (blocks, width) in enumerate(zip(RESNET18_BLOCKS, RESNET18_WIDTHS, strict=True)):
            stride = 1 if index == 0 else 2
            for block in range(blocks):
                stages.append(BasicBlock(channels, width, stride if block == 0 else 1))
                channels = width
        self.stages = nn.Sequential(*stages)
        self.out_channels = channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x))


class ResNetSpatialSoftmaxNet(nn.Module):
    """Image -> ResNet-18 trunk -> 1x1 conv to ``keypoints`` maps -> their expected (x, y)
    in ``[-1, 1]`` -> MLP -> action."""

    def __init__(self, in_channels: int, keypoints: int = SPATIAL_KEYPOINTS,
                 channels_last: bool = True):  # fmt: skip
        super().__init__()
        if keypoints < 1:
            raise ValueError(f"keypoints must be at least 1, got {keypoints}")
        self.trunk = ResNet18Trunk(in_channels)
        self.keypoint_maps = nn.Conv2d(self.trunk.out_channels, keypoints, 1)
        self.soft_argmax = SpatialSoftArgmax()
        self.head = MLPHead(2 * keypoints)
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.to(memory_format=self.memory_format)

    def keypoints(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, keypoints, 2)`` expected positions in ``[-1, 1]`` of the last feature map."""
        maps = self.keypoint_maps(self.trunk(x.contiguous(memory_format=self.memory_format)))
        return self.soft_argmax(maps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.keypoints(x).flatten(1).to(x.dtype))
