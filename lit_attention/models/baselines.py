"""Baselines of thesis section 5.2.2: the relative baseline and full-image networks."""

from __future__ import annotations

import torch

from lit_attention import keys
from lit_attention.models.base import LEARNING_RATE, BasePolicy
from lit_attention.nn.backbone import ConvPolicyNet, MLPHead
from lit_attention.nn.resnet import SPATIAL_KEYPOINTS, ResNetSpatialSoftmaxNet
from lit_attention.preprocess import FULL_SIZES, InputSpec

RESNET_SIZE = (128, 96)  # the ResNet baseline's input: 32x downsampled to a 4x3 keypoint map


class RelativeBaseline(BasePolicy):
    """MLP ``6 -> 64 -> 64 -> 6`` on the target pose in the camera frame (privileged; about
    5K parameters, thesis table 9.6)."""

    trains_faster_in_fp32 = True  # a 5K-parameter MLP: bf16 autocast is 1.4-1.7x slower

    def __init__(
        self, lr: float = LEARNING_RATE, weight_decay: float = 0.0, align_weight: float = 0.0
    ):
        super().__init__(lr, weight_decay, align_weight)
        self.save_hyperparameters()
        self.input_spec = InputSpec(kind="relative")
        self.net = MLPHead(6)

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(batch[keys.INPUT])


class FullImagePolicy(BasePolicy):
    """The shared CNN + MLP on the whole image resized to ``width x height``.

    Args:
        width: input width; the thesis uses 128, 64 and 32.
        height: input height; 96, 48 and 24.
        coord: append CoordConv maps (5 input channels).
        lr: learning rate. weight_decay: AdamW weight decay. align_weight: alignment loss.
        channels_last: keep the CNN and its inputs in channels-last memory format (the same
            numbers, trained 1.0-2x faster on the CPU; ``bench/train.py``).
    """

    def __init__(
        self,
        width: int = 128,
        height: int = 96,
        coord: bool = False,
        lr: float = LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
        channels_last: bool = True,
    ):
        super().__init__(lr, weight_decay, align_weight)
        if (width, height) not in FULL_SIZES:
            sizes = ", ".join(f"{w}x{h}" for w, h in FULL_SIZES)
            raise ValueError(f"full-image size {width}x{height} is not one of {sizes}")
        self.save_hyperparameters()
        self.input_spec = InputSpec(kind="full", width=width, height=height, coord=coord)
        self.net = ConvPolicyNet(
            self.input_spec.channels, width, height, channels_last=channels_last
        )

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(batch[keys.INPUT])


class ResNetSpatialSoftmaxPolicy(BasePolicy):
    """Today's default visual BC encoder on the whole image: a ResNet-18 trunk (from
    scratch) with a spatial softmax of ``keypoints`` maps and the MLP (robomimic, LeRobot).

    Args:
        width: input width, 128. height: input height, 96 (its trunk's last map: 4x3).
        coord: append CoordConv maps (5 input channels).
        keypoints: spatial-softmax keypoints (robomimic: 32).
        lr: learning rate. weight_decay: AdamW weight decay. align_weight: alignment loss.
        channels_last: channels-last memory format for the convolutions (the same numbers).
    """

    def __init__(
        self,
        width: int = 128,
        height: int = 96,
        coord: bool = False,
        keypoints: int = SPATIAL_KEYPOINTS,
        lr: float = LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
        channels_last: bool = True,
    ):
        super().__init__(lr, weight_decay, align_weight)
        if (width, height) != RESNET_SIZE:  # smaller inputs leave the trunk a 1x1 or 2x2 map
            raise ValueError(f"the ResNet-18 baseline reads {RESNET_SIZE[0]}x{RESNET_SIZE[1]} "
                             f"images (its last map is 4x3), got {width}x{height}")  # fmt: skip
        self.save_hyperparameters()
        self.input_spec = InputSpec(kind="full", width=width, height=height, coord=coord)
        self.net = ResNetSpatialSoftmaxNet(self.input_spec.channels, keypoints, channels_last)

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(batch[keys.INPUT])
