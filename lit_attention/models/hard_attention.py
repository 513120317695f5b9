"""Hard-attention controllers (thesis chapter 5): a crop around the target pixel, plus an
encoding of where the crop lies in the image.

Encodings: ``v1`` (raw top-left pixel into the MLP), ``v2`` (normalised corners into the
MLP), ``tile`` (corner maps after conv2), ``coord`` (global CoordConv maps cropped with the
image) and ``pe`` (a NeRF positional encoding of those maps, ``pe_levels`` = L).
At test time the crop centre is the simulator's projected target pixel (privileged, as in the
thesis).
"""

from __future__ import annotations

import torch

from lit_attention import keys
from lit_attention.models.base import LEARNING_RATE, BasePolicy
from lit_attention.nn.backbone import ConvPolicyNet
from lit_attention.nn.encodings import normalised_corners, tile_maps, top_left_pixel
from lit_attention.preprocess import BASE_SIZE, InputSpec

HARD_ATTENTION_ENCODINGS = ("v1", "v2", "tile", "coord", "pe")
_SIDE_DIMS = {"v1": 2, "v2": 4}
_TILE_CHANNELS = 2


class HardAttentionPolicy(BasePolicy):
    """CNN + MLP on a ``window_width x window_height`` crop of the 128x96 image.

    Args:
        window_width: crop width in pixels of the 128x96 image (thesis: 64 or 32).
        window_height: crop height (thesis: 48 or 24).
        encoding: one of ``v1``, ``v2``, ``tile``, ``coord``, ``pe``.
        pe_levels: frequencies L of the positional encoding (``pe`` only; thesis: 1, 2, 5).
        lr: learning rate. weight_decay: AdamW weight decay. align_weight: alignment loss.
        channels_last: keep the CNN and its inputs in channels-last memory format (the same
            numbers, trained 1.0-2x faster on the CPU; ``bench/train.py``).
    """

    def __init__(
        self,
        window_width: int = 32,
        window_height: int = 24,
        encoding: str = "coord",
        pe_levels: int = 1,
        lr: float = LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
        channels_last: bool = True,
    ):
        super().__init__(lr, weight_decay, align_weight)
        if encoding not in HARD_ATTENTION_ENCODINGS:
            allowed = ", ".join(HARD_ATTENTION_ENCODINGS)
            raise ValueError(f"unknown encoding {encoding!r}; choose one of {allowed}")
        if encoding == "pe" and pe_levels < 1:
            raise ValueError(f"pe_levels must be >= 1 for the pe encoding, got {pe_levels}")
        self.save_hyperparameters()
        self.encoding = encoding
        self.input_spec = InputSpec(
            kind="crop",
            width=window_width,
            height=window_height,
            coord=encoding == "coord",
            pe_levels=pe_levels if encoding == "pe" else 0,
        )
        self.net = ConvPolicyNet(
            self.input_spec.channels,
            window_width,
            window_height,
            side_dim=_SIDE_DIMS.get(encoding, 0),
            tile_channels=_TILE_CHANNELS if encoding == "tile" else 0,
            channels_last=channels_last,
        )

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        x = batch[keys.INPUT]
        if self.encoding in ("coord", "pe"):
            return self.net(x)
        boxes = batch[keys.WINDOW_BOX]
        if self.encoding == "v1":
            return self.net(x, side=top_left_pixel(boxes))
        corners = normalised_corners(boxes, *BASE_SIZE)
        if self.encoding == "v2":
            return self.net(x, side=corners)
        height, width = self.net.encoder.conv2_size
        return self.net(x, tile=tile_maps(corners, height, width))
