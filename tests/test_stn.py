"""The attention spatial transformer and its two samplers."""

from __future__ import annotations

import pytest
import torch

from lit_attention.nn.dsae import DSAEEncoder
from lit_attention.nn.stn import (
    AttentionTransformer,
    BilinearSampler,
    KeypointLocalisation,
    LinearisedSampler,
    LocalisationCNN,
    window_theta,
)


def _seeded(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _pixel_centre(index: float, size: int) -> float:
    """Grid coordinate of a pixel centre (``align_corners=False``)."""
    return (2 * index + 1) / size - 1


def test_a_half_scale_window_at_the_centre_is_the_central_64x48_crop():
    image = torch.randn(2, 5, 96, 128)
    for sampler in ("bilinear", "linearised"):
        window = AttentionTransformer(64, 48, sampler)(image, torch.zeros(2, 2), 0.5)
        assert torch.allclose(window, image[:, :, 24:72, 32:96], atol=1e-4)  # fp32 rounding


@pytest.mark.parametrize("sampler", ["bilinear", "linearised"])
def test_windows_are_sampled_in_fp32_under_bf16_autocast(sampler):
    image = torch.rand(4, 5, 96, 128)
    centre = (torch.rand(4, 2) - 0.5).bfloat16()  # a regressor's output under autocast
    leaf = centre.float().requires_grad_()
    torch.manual_seed(0)
    reference = AttentionTransformer(64, 48, sampler)(image, leaf, 0.5)
    (expected,) = torch.autograd.grad(reference.sum(), leaf)
    leaf = centre.requires_grad_()
    torch.manual_seed(0)  # the same jitter
    with torch.autocast("cpu", dtype=torch.bfloat16):
        window = AttentionTransformer(64, 48, sampler)(image, leaf, 0.5)
    assert window.dtype == torch.float32 and torch.equal(window, reference)
    (gradient,) = torch.autograd.grad(window.sum(), leaf)
    assert torch.allclose(gradient.float(), expected, rtol=1e-2)  # rounded to bf16 once


def test_theta_puts_the_scale_on_the_diagonal_and_the_centre_in_the_last_column():
    theta = window_theta(torch.tensor([[0.25, -0.5]]), 0.5)
    assert theta.tolist() == [[[0.5, 0.0, 0.25], [0.0, 0.5, -0.5]]]


def test_the_linearised_forward_equals_bilinear_sampling():
    image = torch.randn(2, 3, 12, 16, dtype=torch.float64)
    grid = torch.rand(2, 5, 7, 2, dtype=torch.float64) * 2.2 - 1.1  # some points outside
    bilinear = BilinearSampler()(image, grid)
    linearised = LinearisedSampler()(image, grid, generator=_seeded())
    assert torch.allclose(linearised, bilinear, atol=1e-12)


def test_on_a_linear_image_the_fitted_gradient_is_the_slope():
    height, width = 24, 32
    ys, xs = torch.meshgrid(
        torch.linspace(-1 + 1 / height, 1 - 1 / height, height, dtype=torch.float64),
        torch.linspace(-1 + 1 / width, 1 - 1 / width, width, dtype=torch.float64),
        indexing="ij",
    )
    image = (0.7 * xs - 0.3 * ys)[None, None]  # intensity linear in grid coordinates
    grid = (torch.rand(1, 4, 4, 2, dtype=torch.float64) - 0.5).requires_grad_()  # inside
    LinearisedSampler()(image, grid, generator=_seeded()).sum().backward()
    expected = torch.tensor([0.7, -0.3], dtype=torch.float64).expand(1, 4, 4, 2)
    assert torch.allclose(grid.grad, expected, atol=1e-6)


def test_the_linearised_grid_gradient_reaches_further_than_bilinear():
    size = 32
    image = torch.zeros(1, 1, size, size, dtype=torch.float64)
    image[0, 0, 16, 16] = 1.0  # one bright pixel
    distances = torch.tensor([0.5, 1.5, 2.0, 3.0], dtype=torch.float64)  # pixels to its right
    x = torch.tensor([_pixel_centre(16 + d, size) for d in distances], dtype=torch.float64)
    y = torch.full_like(x, _pixel_centre(16, size))
    row = torch.stack([x, y], dim=-1)  # a 4x4 output grid (its size sets the jitter): 4 rows
    gradients = {}
    for name, sampler in (("bilinear", BilinearSampler()), ("linearised", LinearisedSampler())):
        grid = row.expand(1, 4, 4, 2).clone().requires_grad_()
        kwargs = {"generator": _seeded()} if name == "linearised" else {}
        sampler(image, grid, **kwargs).sum().backward()
        gradients[name] = grid.grad[0, :, :, 0].sum(dim=0)  # d/dx, over 4 jittered rows
    assert gradients["bilinear"][0] < 0 and (gradients["bilinear"][1:] == 0).all()
    assert (gradients["linearised"][:3] < -1e-3).all()  # downhill, away from the spot


def test_gradcheck_the_transformer_and_the_linearised_input_gradient():
    image = torch.randn(1, 2, 6, 8, dtype=torch.float64, requires_grad=True)
    centre = torch.tensor([[0.1, -0.2]], dtype=torch.float64, requires_grad=True)
    transformer = AttentionTransformer(4, 3, "bilinear")
    assert torch.autograd.gradcheck(lambda i, c: transformer(i, c, 0.5), (image, centre))
    grid = torch.rand(1, 3, 4, 2, dtype=torch.float64) * 1.8 - 0.9
    linearised = LinearisedSampler()
    assert torch.autograd.gradcheck(lambda i: linearised(i, grid, generator=_seeded()), (image,))


def test_bad_sampler_arguments_are_refused():
    with pytest.raises(ValueError, match="unknown sampler 'nearest'; choose from"):
        AttentionTransformer(64, 48, "nearest")
    with pytest.raises(ValueError, match="copies must be at least 4"):
        LinearisedSampler(copies=3)


def test_localisation_networks_start_at_the_image_centre():
    cnn = LocalisationCNN(5, 128, 96)
    assert cnn.regressor[0].in_features == 960  # original code section 3
    images = torch.randn(3, 5, 96, 128)
    assert torch.equal(cnn(images), torch.zeros(3, 2))
    keypoints = KeypointLocalisation(DSAEEncoder(4), 8, scale_input=True)
    assert torch.equal(keypoints(images, torch.tensor(0.7)), torch.zeros(3, 2))
    with pytest.raises(ValueError, match="takes the window scale as an input"):
        keypoints(images)
