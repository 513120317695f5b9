"""Where a network without a gaze of its own is sensitive to the image: the input-gradient
("vanilla gradient") saliency of Simonyan, Vedaldi and Zisserman (2014), the standard cheap
attribution: the absolute gradient of the action's norm with respect to the input pixels,
the largest over the colour channels. One backward pass a frame; used by the grounding
metrics only (the films keep showing what a policy itself computed)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from lit_attention import keys
from lit_attention.policy import Gaze
from lit_attention.preprocess import COLOUR_CHANNELS


def input_gradient_saliency(policy, observation: dict[str, Any]) -> np.ndarray:
    """``(h, w)`` saliency of one observation at the network input's resolution."""
    # inference_mode(False): a rollout inside Lightning's validation loop runs in inference mode
    with (
        torch.inference_mode(False),
        torch.enable_grad(),
        torch.autocast(policy.device.type, enabled=False),
    ):
        batch = policy._observation_batch(observation)
        image = batch[keys.INPUT].detach().clone().requires_grad_(True)
        action = policy({**batch, keys.INPUT: image})[0]
        (gradient,) = torch.autograd.grad(action.float().norm(), image)
    return gradient[0, :COLOUR_CHANNELS].abs().amax(dim=0).cpu().numpy()


def grounding_gazes(policy, observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
    """Where ``policy`` looked at each observation for the grounding metrics: its own
    :meth:`gazes` where it has any; for a feed-forward network that reads the whole image,
    its saliency at every observation it acted on (all but the last). A recurrent network's
    saliency would need its state at each step, so it is not given (``None``; a
    ``SequencePolicy`` returns its gazes without calling this)."""
    gazes = policy.gazes(observations)
    if any(g is not None for g in gazes) or policy.input_spec.kind != "full":
        return gazes
    acted = observations[:-1]
    return [*(Gaze(attention=input_gradient_saliency(policy, o), saliency=True) for o in acted),
            None]  # fmt: skip
