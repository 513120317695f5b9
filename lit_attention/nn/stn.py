"""Attention spatial transformer and its samplers (thesis chapter 8; original code section 3).

The transformer crops a window of the input by sampling it on the grid of
``theta = [[s, 0, tx], [0, s, ty]]``: scale ``s`` of the input's size (0.5 gives 64x48 and
0.25 gives 32x24 of a 128x96 image), centred at ``(tx, ty)`` in ``[-1, 1]`` coordinates.
Two samplers take the same ``(input, grid)`` and give the same values:

- :class:`BilinearSampler`: ``grid_sample``; the gradient with respect to the grid sees only
  the four pixels around each sample point, so a window far from anything useful gets none.
- :class:`LinearisedSampler` (linearised multi-sampling, Jiang et al. 2019): samples copies
  of the grid jittered around each point, fits the local intensity gradient by least squares
  and passes it back as the gradient with respect to the grid, which then sees a few pixels
  around each point. Its forward value is the bilinear sample; its grid gradient is a
  surrogate by design (it is not the derivative of the forward value).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from lit_attention.nn.backbone import HIDDEN

GRID_COPIES = 8  # the sample grid and 7 jittered copies (original code section 3)
JITTER = 0.5  # jitter std 0.5 / W and 0.5 / H in grid units, W x H the output's size
PUSH_AWAY = 2.0  # push-away std 2 / W and 2 / H in grid units, W x H the input's size
RIDGE = 1e-9  # times the normal matrix's trace: keeps it invertible if copies coincide


class BilinearSampler(nn.Module):
    """``grid_sample`` with bilinear interpolation and zero padding."""

    def forward(self, input: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
        return F.grid_sample(
            input, grid, mode="bilinear", padding_mode="zeros", align_corners=False
        )


class LinearisedSampler(nn.Module):
    """Linearised multi-sampling: forward equal to bilinear sampling, with the grid gradient
    from a least-squares fit of the intensity around each sample point.

    Args:
        copies: grid copies, the first unjittered (original code: 8).
        jitter: std of the jitter, times 1 / W and 1 / H of the output (original code: 0.5).
        push_away: std of the wider push-away term, times 1 / W and 1 / H of the input
            (original code: 2).
    """

    def __init__(
        self, copies: int = GRID_COPIES, jitter: float = JITTER, push_away: float = PUSH_AWAY
    ):
        super().__init__()
        if copies < 4:
            raise ValueError(f"copies must be at least 4 to fit a gradient and bias, got {copies}")
        self.copies, self.jitter, self.push_away = copies, jitter, push_away

    def jittered(self, grid: torch.Tensor, input_size: tuple[int, int], generator=None):
        """``(B, copies, h, w, 2)``: the grid, then ``copies - 1`` jittered copies. The
        jitter and the push-away term are independent Gaussians, drawn as their sum."""
        batch, height, width, _ = grid.shape
        jitter = self.jitter / grid.new_tensor([width, height])
        push = self.push_away / grid.new_tensor(input_size)
        std = (jitter.pow(2) + push.pow(2)).sqrt()
        shape = (batch, self.copies - 1, height, width, 2)
        noise = torch.randn(shape, generator=generator, dtype=grid.dtype, device=grid.device)
        return torch.cat([grid[:, None], grid[:, None] + noise * std], dim=1)

    def forward(self, input: torch.Tensor, grid: torch.Tensor, generator=None) -> torch.Tensor:
        batch, channels, in_height, in_width = input.shape
        _, height, width, _ = grid.shape
        points = self.jittered(grid.detach(), (in_width, in_height), generator)
        # the copies stacked along the output's height: one pass over the input, not copies
        samples = F.grid_sample(
            input, points.reshape(batch, self.copies * height, width, 2),
            mode="bilinear", padding_mode="zeros", align_corners=False,
        )  # fmt: skip
        samples = samples.reshape(batch, channels, self.copies, height, width)
        centre = samples[:, :, 0]
        with torch.no_grad():
            gx, gy = self.fit_gradient(samples, points)  # (B, C, h, w) each
        offset = grid - grid.detach()  # zero, but carries the gradient to the grid
        return (
            centre
            + gx * offset[None, ..., 0].transpose(0, 1)
            + gy * offset[None, ..., 1].transpose(0, 1)
        )

    @staticmethod
    def fit_gradient(samples: torch.Tensor, points: torch.Tensor):
        """Per output pixel the least-squares fit ``dI = gx dx + gy dy + b`` of each copy's
        intensity difference to the centre copy against its offset, solved in closed form
        (Cramer's rule on the 3x3 normal equations): ``gx, gy`` ``(B, C, h, w)`` in
        intensity per grid unit. ``samples`` ``(B, C, copies, h, w)``, ``points`` ``(B,
        copies, h, w, 2)``."""
        d_intensity = samples[:, :, 1:] - samples[:, :, :1]  # (B, C, n, h, w)
        d_points = points[:, 1:] - points[:, :1]  # (B, n, h, w, 2)
        dx, dy = d_points[..., 0], d_points[..., 1]  # (B, n, h, w)
        a, b, c = dx.pow(2).sum(1), (dx * dy).sum(1), dy.pow(2).sum(1)
        d, e, f = dx.sum(1), dy.sum(1), torch.full_like(a, dx.shape[1])
        ridge = RIDGE * (a + c + f)
        a, c, f = a + ridge, c + ridge, f + ridge
        r1 = (dx[:, None] * d_intensity).sum(2)  # (B, C, h, w)
        r2 = (dy[:, None] * d_intensity).sum(2)
        r3 = d_intensity.sum(2)
        cof11, cof12, cof13 = c * f - e * e, d * e - b * f, b * e - c * d
        cof22, cof23 = a * f - d * d, b * d - a * e
        det = (a * cof11 + b * cof12 + d * cof13)[:, None]
        gx = (cof11[:, None] * r1 + cof12[:, None] * r2 + cof13[:, None] * r3) / det
        gy = (cof12[:, None] * r1 + cof22[:, None] * r2 + cof23[:, None] * r3) / det
        return gx, gy


SAMPLERS = {"bilinear": BilinearSampler, "linearised": LinearisedSampler}


def grid_to_pixels(points, size):
    """Grid coordinates in ``[-1, 1]`` (``align_corners=False``) as pixel positions in an
    image of ``size`` (width, height); tensors or arrays."""
    return (points + 1) / 2 * size


def pixels_to_grid(pixels, size):
    """The inverse of :func:`grid_to_pixels`."""
    return pixels / size * 2 - 1


LOCALISATION_CHANNELS = (16, 32, 64)  # CNN localisation: 5 s4 (16), 5 s2 (32), 5 s2 (64)
LOCALISATION_STRIDES = (4, 2, 2)  # (original code section 3); 960 features on 128x96


def centre_regressor(in_dim: int, hidden_layers: int, hidden: int = HIDDEN) -> nn.Sequential:
    """MLP ``in -> 64 (-> 64) -> 2`` whose last layer starts at zero: every window starts at
    the image centre (the identity translation), as in the original."""
    layers: list[nn.Module] = []
    previous = in_dim
    for _ in range(hidden_layers):
        layers += [nn.Linear(previous, hidden), nn.ReLU()]
        previous = hidden
    last = nn.Linear(previous, 2)
    nn.init.zeros_(last.weight)
    nn.init.zeros_(last.bias)
    return nn.Sequential(*layers, last)


class LocalisationCNN(nn.Module):
    """Window centres from the image: conv 5 s4 (16), 5 s2 (32), 5 s2 (64), no padding,
    each BatchNorm + ReLU, flattened (960 on 128x96), MLP 64 -> 2 (original code section 3).
    With ``scale_input`` the current window scale joins the flattened features."""

    def __init__(self, in_channels: int, width: int, height: int, scale_input: bool = False):
        super().__init__()
        layers: list[nn.Module] = []
        previous = in_channels
        for out, stride in zip(LOCALISATION_CHANNELS, LOCALISATION_STRIDES, strict=True):
            layers += [nn.Conv2d(previous, out, 5, stride), nn.BatchNorm2d(out), nn.ReLU()]
            previous = out
            width, height = (width - 5) // stride + 1, (height - 5) // stride + 1
        if width < 1 or height < 1:
            raise ValueError("the input is too small for the localisation CNN")
        self.convs = nn.Sequential(*layers)
        self.scale_input = scale_input
        self.regressor = centre_regressor(previous * width * height + scale_input, 1)

    def forward(self, images: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
        return self.regressor(_with_scale(self.convs(images).flatten(1), scale, self.scale_input))


class KeypointLocalisation(nn.Module):
    """Window centres from the keypoints of a (pretrained, fine-tuned) DSAE encoder on the
    RGB channels: ``2k`` features (+ the scale) -> 64 -> 64 -> 2 (original code section 3)."""

    def __init__(self, encoder: nn.Module, latent_dim: int, scale_input: bool = False):
        super().__init__()
        self.encoder = encoder
        self.scale_input = scale_input
        self.regressor = centre_regressor(latent_dim + scale_input, 2)

    def forward(self, images: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
        keypoints = self.encoder(images[:, :3])
        return self.regressor(_with_scale(keypoints, scale, self.scale_input))


def _with_scale(features: torch.Tensor, scale: torch.Tensor | None, wanted: bool) -> torch.Tensor:
    if not wanted:
        return features
    if scale is None:
        raise ValueError("this localisation network takes the window scale as an input")
    scale = torch.as_tensor(scale, dtype=features.dtype, device=features.device)
    return torch.cat([features, scale.expand(len(features), 1)], dim=1)


def window_theta(centre: torch.Tensor, scale: torch.Tensor | float) -> torch.Tensor:
    """``(B, 2, 3)`` affine matrices ``[[s, 0, tx], [0, s, ty]]`` for centres ``(B, 2)``."""
    scale = torch.as_tensor(scale, dtype=centre.dtype, device=centre.device).expand(len(centre))
    zero = torch.zeros_like(scale)
    rows = [
        torch.stack([scale, zero, centre[:, 0]], 1),
        torch.stack([zero, scale, centre[:, 1]], 1),
    ]
    return torch.stack(rows, dim=1)


class AttentionTransformer(nn.Module):
    """Samples a ``width`` x ``height`` window at scale ``s`` centred at ``(tx, ty)``.

    Args:
        width: output width in pixels (64 for s = 0.5 on a 128-wide input).
        height: output height in pixels.
        sampler: ``bilinear`` or ``linearised``.
    """

    def __init__(self, width: int, height: int, sampler: str = "bilinear"):
        super().__init__()
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}; choose from {sorted(SAMPLERS)}")
        self.width, self.height = width, height
        self.sampler = SAMPLERS[sampler]()

    def forward(
        self, input: torch.Tensor, centre: torch.Tensor, scale: torch.Tensor | float
    ) -> torch.Tensor:
        size = [len(input), input.shape[1], self.height, self.width]
        # At least fp32, even under bf16 autocast: a bf16 grid places samples to about half
        # a pixel, and the linearised sampler's 3x3 solve cancels in bf16 (its gradient came
        # out NaN in the retraining stage under bf16-mixed).
        dtype = torch.promote_types(input.dtype, torch.float32)
        with torch.autocast(input.device.type, enabled=False):
            theta = window_theta(centre.to(dtype), scale)
            grid = F.affine_grid(theta, size, align_corners=False)
            return self.sampler(input.to(dtype), grid)


class STNPolicyNet(nn.Module):
    """A localisation network, the attention transformer and a crop controller: images
    ``(B, C, H, W)`` to actions (and the window centres) through a window of
    ``window_size`` pixels at the current scale (a buffer, saved with the weights;
    annealing changes it, and with ``scale_input`` the localisation network reads it)."""

    def __init__(
        self,
        locate: nn.Module,
        controller: nn.Module,
        window_size: tuple[int, int],
        scale: float,
        sampler: str = "bilinear",
        scale_input: bool = False,
    ):
        super().__init__()
        self.locate, self.controller = locate, controller
        self.transformer = AttentionTransformer(*window_size, sampler)
        self.scale_input = scale_input
        self.register_buffer("current_scale", torch.tensor(float(scale)))

    def centres(self, images: torch.Tensor) -> torch.Tensor:
        """Window centres ``(B, 2)`` in ``[-1, 1]``."""
        return self.locate(images, self.current_scale if self.scale_input else None)

    def crop(self, images: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
        return self.transformer(images, centres, self.current_scale)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions ``(B, 6)`` and the window centres ``(B, 2)`` they were read through."""
        centres = self.centres(images)
        return self.controller(self.crop(images, centres)), centres

    @torch.no_grad()
    def box(self, images: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """The first image's window ``(x0, y0, x1, y1)`` in pixels of an image of ``size``."""
        pixels = torch.tensor(size, dtype=torch.float64)
        middle = grid_to_pixels(self.centres(images)[0].double().cpu(), pixels)
        half = float(self.current_scale) * pixels / 2
        return torch.cat([middle - half, middle + half])
