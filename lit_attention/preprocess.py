"""The one preprocessing path from raw frames to network inputs (NumPy only).

Both the DataModules (over every cached frame, once) and ``Policy.act`` (one frame per control
step) call :func:`network_inputs`, so training and closed-loop control see identical tensors.

Conventions (thesis chapter 5, original code section 3):

- images are scaled to ``[-1, 1]``; actions are not normalised;
- CoordConv maps are x then y, normalised to ``[-1, 1]`` over the *full* image, and cropped
  with it, so a crop carries where it came from;
- a hard-attention crop is centred where the policy looks (by default the target pixel, see
  ``BasePolicy.window_centres``) and shifted to lie inside the image;
- the NeRF positional encoding replaces the two coordinate maps by ``sin/cos(2^i pi p)`` of
  both, ``i < L``: ``4L`` channels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from lit_attention import keys

InputKind = Literal["relative", "full", "crop"]
FULL_SIZES = ((128, 96), (64, 48), (32, 24))
"""Full-image resolutions of the thesis baselines (table 5.1)."""
COLOUR_CHANNELS = 3  # a network input's first channels; CoordConv's (or PE) maps follow them
BASE_SIZE = (128, 96)
"""Resolution crops are taken from: windows keep the full image's pixel density (original)."""


@dataclass(frozen=True)
class InputSpec:
    """What a policy's network reads.

    ``kind``: ``relative`` (the 6-d target pose), ``full`` (the resized image) or ``crop`` (a
    ``width x height`` window of the 128x96 image around the target pixel).
    ``coord``: append the global CoordConv maps. ``pe_levels``: replace them by a positional
    encoding with that many frequencies (0 = none).
    """

    kind: InputKind = "full"
    width: int = 128
    height: int = 96
    coord: bool = False
    pe_levels: int = 0

    def __post_init__(self) -> None:
        if self.kind not in ("relative", "full", "crop"):
            raise ValueError(f"input kind {self.kind!r} is not one of relative, full, crop")
        if self.kind == "crop" and not (
            8 <= self.width <= BASE_SIZE[0] and 8 <= self.height <= BASE_SIZE[1]
        ):
            w, h = BASE_SIZE
            raise ValueError(
                f"crop window {self.width}x{self.height} does not fit the {w}x{h} image "
                f"(allowed 8..{w} x 8..{h})"
            )
        if self.kind == "full" and not (8 <= self.width <= 1024 and 8 <= self.height <= 1024):
            raise ValueError(f"image size {self.width}x{self.height} must be 8..1024 per side")
        if self.pe_levels < 0 or self.pe_levels > 10:
            raise ValueError(f"positional encoding levels {self.pe_levels} must be 0..10")

    @property
    def channels(self) -> int:
        """Input channels of the network (0 for the relative baseline)."""
        if self.kind == "relative":
            return 0
        if self.pe_levels:
            return 3 + 4 * self.pe_levels
        return 5 if self.coord else 3


WindowCentres = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``window_centres(images, target_pixels)``: where each crop is centred, in the images'
pixels. Called once per demonstration, on its frames in order, so a locator may carry state
along a demonstration (the RL cropping agent moves its window from the previous frame's)."""
FrozenFeatures = Callable[[Any], Any]
"""A frozen feature extractor: a batch of network inputs (a tensor) to features, computed once
per frame by the DataModule."""


@dataclass(frozen=True)
class DataRequest:
    """What a model needs from its DataModule, named once: the handshake between the two.

    A model returns it from ``data_request()``; the DataModule takes it with ``use(request)``
    before ``setup``. ``input`` is what the network reads; ``window_centres`` (crop inputs)
    where its windows go (``None``: on the target pixel); ``frozen_features`` a frozen network
    whose outputs replace the inputs, cached on disk under ``feature_key`` (a key of that
    network's weights)."""

    input: InputSpec
    window_centres: WindowCentres | None = None
    frozen_features: FrozenFeatures | None = None
    feature_key: str | None = None

    def __post_init__(self) -> None:
        if (self.frozen_features is None) != (self.feature_key is None):
            raise ValueError("frozen_features and feature_key come together: pass both or none")


def coordinate_maps(width: int, height: int) -> np.ndarray:
    """CoordConv maps ``(2, H, W)``: x then y, each in ``[-1, 1]``."""
    xs = np.linspace(-1.0, 1.0, width, dtype=np.float32)
    ys = np.linspace(-1.0, 1.0, height, dtype=np.float32)
    return np.stack(
        [np.broadcast_to(xs, (height, width)), np.broadcast_to(ys[:, None], (height, width))]
    )


def positional_encoding(maps: np.ndarray, levels: int) -> np.ndarray:
    """NeRF encoding ``sin/cos(2^i pi p)`` of each map, ``i < levels``: ``(4 L, H, W)``."""
    out = []
    for channel in maps:
        for i in range(levels):
            out += [np.sin((2.0**i) * np.pi * channel), np.cos((2.0**i) * np.pi * channel)]
    return np.stack(out).astype(np.float32)


def centred_boxes(
    pixels: np.ndarray, window: tuple[int, int], image: tuple[int, int]
) -> np.ndarray:
    """Window boxes ``(N, 4)`` as ``(x0, y0, x1, y1)``: windows centred on ``pixels`` (N, 2),
    shifted to lie inside the image. A pixel that is not finite centres the window."""
    (w, h), (width, height) = window, image
    pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    centre = np.where(np.isfinite(pixels), pixels, [width / 2, height / 2])
    x0 = np.clip(np.round(centre[:, 0] - w / 2), 0, width - w)
    y0 = np.clip(np.round(centre[:, 1] - h / 2), 0, height - h)
    return np.stack([x0, y0, x0 + w, y0 + h], axis=1).astype(np.float32)


def resize_images(images: np.ndarray, width: int, height: int) -> np.ndarray:
    """uint8 ``(N, H, W, 3)`` area-resized to ``width x height`` (unchanged if already)."""
    if images.shape[1:3] == (height, width):
        return np.asarray(images)
    return np.stack(
        [cv2.resize(im, (width, height), interpolation=cv2.INTER_AREA) for im in images]
    )


def _to_unit_range(images: np.ndarray) -> np.ndarray:
    """uint8 ``(N, H, W, 3)`` to float32 ``(N, 3, H, W)`` in ``[-1, 1]``."""
    return np.asarray(images, dtype=np.float32).transpose(0, 3, 1, 2) / 127.5 - 1.0


def _extra_maps(spec: InputSpec, width: int, height: int) -> np.ndarray | None:
    if not (spec.coord or spec.pe_levels):
        return None
    maps = coordinate_maps(width, height)
    return positional_encoding(maps, spec.pe_levels) if spec.pe_levels else maps


def window_boxes(centres: np.ndarray, spec: InputSpec, image_size: tuple[int, int]) -> np.ndarray:
    """Window boxes ``(N, 4)`` in the pixels of images of ``image_size`` (``(width, height)``):
    the windows of ``spec`` centred on ``centres`` (given in those pixels)."""
    base_w, base_h = BASE_SIZE
    scale = np.array([base_w / image_size[0], base_h / image_size[1]])
    boxes = centred_boxes(np.asarray(centres) * scale, (spec.width, spec.height), BASE_SIZE)
    return boxes / np.tile(scale, 2)


def network_inputs(
    images: np.ndarray, centres: np.ndarray, relative_poses: np.ndarray, spec: InputSpec
) -> dict[str, np.ndarray]:
    """Network inputs for a stack of raw frames.

    ``images``: uint8 ``(N, H, W, 3)`` as rendered; ``centres`` ``(N, 2)``: where each crop
    window is centred, in those pixels (the policy chooses them; ignored unless ``spec`` is a
    crop); ``relative_poses`` ``(N, 6)``. Returns ``{keys.INPUT: float32 (N, C, h, w) or
    (N, 6)}`` plus ``keys.WINDOW_BOX`` (in 128x96 pixels) for crops.
    """
    if spec.kind == "relative":
        return {keys.INPUT: np.array(relative_poses, dtype=np.float32).reshape(-1, 6)}
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError(f"images must be uint8 (N, H, W, 3), got {images.dtype} {images.shape}")
    if spec.kind == "full":
        x = _to_unit_range(resize_images(images, spec.width, spec.height))
        maps = _extra_maps(spec, spec.width, spec.height)
        if maps is not None:
            x = np.concatenate([x, np.broadcast_to(maps, (len(x), *maps.shape))], axis=1)
        return {keys.INPUT: np.ascontiguousarray(x)}

    base_w, base_h = BASE_SIZE
    scale = np.array([base_w / images.shape[2], base_h / images.shape[1]])
    boxes = centred_boxes(np.asarray(centres) * scale, (spec.width, spec.height), BASE_SIZE)
    full = _to_unit_range(resize_images(images, base_w, base_h))
    maps = _extra_maps(spec, base_w, base_h)
    channels = spec.channels
    x = np.empty((len(full), channels, spec.height, spec.width), dtype=np.float32)
    for i, (x0, y0, x1, y1) in enumerate(boxes.astype(int)):
        x[i, :3] = full[i, :, y0:y1, x0:x1]
        if maps is not None:
            x[i, 3:] = maps[:, y0:y1, x0:x1]
    return {keys.INPUT: x, keys.WINDOW_BOX: boxes}


def observation_inputs(
    observation: dict, spec: InputSpec, centre: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """:func:`network_inputs` for one simulator observation (a batch of one); the window is
    centred on ``centre`` (default: the target pixel)."""
    image = observation.get(keys.IMAGE)
    if centre is None:
        centre = observation[keys.TARGET_PIXEL]
    return network_inputs(
        None if image is None else np.asarray(image)[None],
        np.asarray(centre, dtype=np.float64).reshape(1, 2),
        np.asarray(observation[keys.RELATIVE_POSE])[None],
        spec,
    )
