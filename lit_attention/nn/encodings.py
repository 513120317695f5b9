"""Encodings of where a hard-attention crop came from (thesis section 5.1).

All take window boxes ``(B, 4)`` as ``(x0, y0, x1, y1)`` in pixels of the 128x96 image.
"""

from __future__ import annotations

import torch


def top_left_pixel(boxes: torch.Tensor) -> torch.Tensor:
    """V1: the raw (unnormalised) top-left pixel, ``(B, 2)``."""
    return boxes[:, :2]


def normalised_corners(boxes: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """V2 / Tile: top-left and bottom-right corners scaled to ``[-1, 1]``, ``(B, 4)``."""
    scale = boxes.new_tensor([width, height, width, height])
    return boxes / scale * 2.0 - 1.0


def tile_maps(corners: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Tile the normalised corners into two ``(H, W)`` maps, ``(B, 2, H, W)``.

    Map 0 carries the top-left corner, map 1 the bottom-right one; each repeats its ``(x, y)``
    pair across the map (x in even columns, y in odd ones). Two channels match the original
    code's BN2 of 34 channels and the thesis's parameter counts.
    """
    columns = torch.arange(width, device=corners.device) % 2  # 0 -> x, 1 -> y
    top_left = corners[:, 0:2][:, columns]  # (B, W)
    bottom_right = corners[:, 2:4][:, columns]
    maps = torch.stack([top_left, bottom_right], dim=1)  # (B, 2, W)
    return maps[:, :, None, :].expand(-1, -1, height, -1)
