"""The meta step of MetaSTN (thesis chapter 8; original code section 4), in plain torch.

MetaSTN learns where to look by asking which window makes the controller generalise: one SGD
step adapts the controller to a training batch seen through the windows the localisation
network places, and the adapted controller's loss on a validation batch is differentiated
with respect to the localisation network, through the adapted weights (a second-order path)
and through the validation windows. :func:`adapted_parameters` takes the inner step
functionally, so the controller module itself is not changed.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn
from torch.func import functional_call

Locate = Callable[[torch.Tensor], torch.Tensor]
"""Images ``(B, C, H, W)`` to window centres ``(B, 2)`` in ``[-1, 1]``."""
Crop = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""``(images, centres)`` to windows ``(B, C, h, w)``."""


def adapted_parameters(
    module: nn.Module, loss: torch.Tensor, lr: float, create_graph: bool = True
) -> dict[str, torch.Tensor]:
    """``module``'s trainable parameters after one SGD step on ``loss``, as new tensors that
    keep the graph to ``loss`` (``create_graph``): the gradient of anything computed with
    them reaches what ``loss`` depended on, second order included."""
    named = [(name, p) for name, p in module.named_parameters() if p.requires_grad]
    gradients = torch.autograd.grad(loss, [p for _, p in named], create_graph=create_graph)
    return {name: p - lr * g for (name, p), g in zip(named, gradients, strict=True)}


def meta_loss(
    controller: nn.Module,
    locate: Locate,
    crop: Crop,
    train: tuple[torch.Tensor, torch.Tensor],
    val: tuple[torch.Tensor, torch.Tensor],
    inner_lr: float,
    loss_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] = nn.functional.mse_loss,
) -> torch.Tensor:
    """The validation loss of ``controller`` after one inner SGD step (``inner_lr``) on the
    training batch, both batches ``(images, actions)`` seen through the windows ``locate``
    places; its gradient with respect to ``locate``'s parameters is the meta-gradient."""
    (train_images, train_actions), (val_images, val_actions) = train, val
    inner = loss_fn(controller(crop(train_images, locate(train_images))), train_actions)
    adapted = adapted_parameters(controller, inner, inner_lr)
    val_windows = crop(val_images, locate(val_images))
    return loss_fn(functional_call(controller, adapted, (val_windows,)), val_actions)
