"""The MetaSTN meta step: the second-order gradient through one inner SGD step."""

from __future__ import annotations

import torch
from torch import nn

from lit_attention.nn.meta import adapted_parameters, meta_loss
from lit_attention.nn.stn import AttentionTransformer

INNER_LR = 0.5


def _tiny_problem():
    torch.manual_seed(0)
    locate = nn.Sequential(nn.Flatten(), nn.Linear(2 * 6 * 8, 2), nn.Tanh()).double()
    controller = nn.Sequential(nn.Flatten(), nn.Linear(2 * 3 * 4, 3)).double()
    transformer = AttentionTransformer(4, 3, "bilinear")

    def crop(images, centres):
        return transformer(images, centres, 0.5)

    batches = [
        (torch.randn(5, 2, 6, 8, dtype=torch.float64), torch.randn(5, 3, dtype=torch.float64))
        for _ in range(2)
    ]
    return locate, controller, crop, batches


def _finite_difference(loss_of, parameters, eps=1e-6) -> list[torch.Tensor]:
    estimates = []
    for p in parameters:
        estimate = torch.zeros_like(p)
        flat = p.data.view(-1)  # moved in place; the loss itself needs autograd
        for i in range(p.numel()):
            flat[i] += eps
            up = loss_of().item()
            flat[i] -= 2 * eps
            down = loss_of().item()
            flat[i] += eps
            estimate.view(-1)[i] = (up - down) / (2 * eps)
        estimates.append(estimate)
    return estimates


def test_the_meta_gradient_matches_finite_differences_and_needs_the_second_order_term():
    locate, controller, crop, (train, val) = _tiny_problem()

    def loss_of():
        return meta_loss(controller, locate, crop, train, val, INNER_LR)

    parameters = list(locate.parameters())
    analytic = torch.autograd.grad(loss_of(), parameters)
    numeric = _finite_difference(loss_of, parameters)
    for a, n in zip(analytic, numeric, strict=True):
        assert torch.allclose(a, n, atol=1e-7, rtol=1e-5)

    def first_order_loss():  # the adapted weights cut off from the localisation network
        windows = crop(train[0], locate(train[0]))
        inner = nn.functional.mse_loss(controller(windows), train[1])
        adapted = {
            k: v.detach() for k, v in adapted_parameters(controller, inner, INNER_LR).items()
        }
        val_windows = crop(val[0], locate(val[0]))
        return nn.functional.mse_loss(
            torch.func.functional_call(controller, adapted, (val_windows,)), val[1]
        )

    first_order = torch.autograd.grad(first_order_loss(), parameters)
    assert not torch.allclose(first_order[0], analytic[0], atol=1e-7, rtol=1e-5)


def test_the_inner_step_leaves_the_controller_unchanged():
    locate, controller, crop, (train, val) = _tiny_problem()
    before = {k: v.clone() for k, v in controller.state_dict().items()}
    meta_loss(controller, locate, crop, train, val, INNER_LR).backward()
    assert all(torch.equal(before[k], v) for k, v in controller.state_dict().items())
    assert all(p.grad is not None for p in locate.parameters())
