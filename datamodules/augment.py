"""Training-time image augmentation: DrQ's random shift (Kostrikov, Yarats and Fergus 2020),
the standard augmentation for pixel control. Each training batch's frames are padded by
``pad`` pixels (edge pixels repeated) and cropped back to their size at a random offset, so
the picture moves by up to ``pad`` pixels in each direction. Only the colour channels move:
CoordConv's coordinate maps keep saying where each pixel of the frame is. Applied to the
training loader alone, never to validation or test batches, nor at rollout time."""

from __future__ import annotations

from collections.abc import Iterator

import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from lit_attention import keys
from lit_attention.preprocess import COLOUR_CHANNELS

AUGMENTATIONS = ("none", "shift")
DRQ_PAD = 4  # DrQ's pad for its 84x84 frames (Kostrikov et al. 2020): up to 4 px each way


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator) -> torch.Tensor:
    """``images`` ``(B, C, H, W)`` or sequences ``(B, T, C, H, W)`` (one shift per
    sequence) with their colour channels shifted by up to ``pad`` pixels, each its own."""
    if images.dim() == 5:
        batch, steps = images.shape[:2]
        flat = images.transpose(0, 1).reshape(steps, batch, *images.shape[2:])
        shifts = _offsets(batch, pad, generator)
        shifted = torch.stack([_shifted(frame, pad, shifts) for frame in flat])
        return shifted.transpose(0, 1).contiguous()
    return _shifted(images, pad, _offsets(len(images), pad, generator))


def _offsets(count: int, pad: int, generator: torch.Generator) -> torch.Tensor:
    return torch.randint(0, 2 * pad + 1, (count, 2), generator=generator)


def _shifted(images: torch.Tensor, pad: int, offsets: torch.Tensor) -> torch.Tensor:
    height, width = images.shape[-2:]
    colour = images[:, :COLOUR_CHANNELS]
    padded = F.pad(colour.float(), (pad, pad, pad, pad), mode="replicate").to(colour.dtype)
    moved = torch.stack([padded[i, :, y : y + height, x : x + width]
                         for i, (x, y) in enumerate(offsets.tolist())])  # fmt: skip
    return torch.cat([moved, images[:, COLOUR_CHANNELS:]], dim=1)


class AugmentedLoader:
    """A training loader whose batches' input frames are shifted (:func:`random_shift`),
    drawn from its own seeded generator, so a seed gives the same shifts every run."""

    def __init__(self, loader: DataLoader, pad: int, seed: int):
        self.loader, self.pad = loader, pad
        self.generator = torch.Generator().manual_seed(seed)

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        for batch in self.loader:
            images = batch[keys.INPUT]
            if images.dim() < 4:
                raise ValueError("augment: shift needs image inputs, not features")
            yield {**batch, keys.INPUT: random_shift(images, self.pad, self.generator)}

    def __len__(self) -> int:
        return len(self.loader)
