"""Benchmark: several seeds of CoordConv 32x24 trained together in one stacked step, against
training them one after another.

Both loops train ``--members`` ``HardAttentionPolicy(32, 24, "coord")`` networks, each from its
own seed and on its own batches (synthetic crops of the network's input shape, batch 32):

- ``one after another``: each member's own step as the project trains it (channels-last CNN,
  fused Adam), member after member;
- ``stacked``: the members' parameters and batch-norm buffers stacked (``torch.func``), one
  ``vmap`` of the network over them (its convolutions become grouped ones, batch norm stays
  per member) and one fused Adam over the stacked parameters, which is each member's own
  Adam since Adam works element by element.

The stacked step's first losses are checked against the members' own before timing. Budget
(bench/budgets.py, ``TRAIN_STACKED_SEEDS``): stacked at least 2x the samples/s of one after
another, or 80% of the cap where that is lower. The script prints the share of a member's
step spent in convolution kernels, which bounds what stacking can save: only the rest of the
step is paid once instead of N times (the cap). Exits 1 when the budget is missed.

    python bench/stacked_seeds.py [--members 3] [--steps 40] [--repeats 2]
"""

from __future__ import annotations

import argparse
import copy
import sys
import time

import torch
import torch.nn.functional as F
from budgets import TRAIN_STACKED_SEEDS, TRAIN_STACKED_SHARE_OF_CAP, check, exit_code
from torch.func import functional_call, stack_module_state, vmap

from lit_attention import keys
from lit_attention.models.hard_attention import HardAttentionPolicy

BATCH = 32
CONVOLUTION_OPS = ("aten::mkldnn_convolution", "aten::convolution_backward")


def member(seed: int, channels_last: bool) -> HardAttentionPolicy:
    torch.manual_seed(seed)
    return HardAttentionPolicy(32, 24, "coord", channels_last=channels_last).train()


def batches(members: int, steps: int) -> list[list[dict[str, torch.Tensor]]]:
    """Per step, one batch per member (its own data order)."""
    shape = member(0, True).input_spec
    generator = torch.Generator().manual_seed(0)

    def batch() -> dict[str, torch.Tensor]:
        crops = torch.randn(BATCH, shape.channels, shape.height, shape.width, generator=generator)
        return {keys.INPUT: crops, keys.ACTION: torch.randn(BATCH, 6, generator=generator)}

    return [[batch() for _ in range(members)] for _ in range(steps)]


def one_after_another(data, members: int) -> float:
    """Samples/s of the members' own steps, one member after another."""
    models = [member(seed, True) for seed in range(members)]
    optimisers = [model.configure_optimizers() for model in models]
    start = time.perf_counter()
    for step in data:
        for model, optimiser, batch in zip(models, optimisers, step, strict=True):
            optimiser.zero_grad(set_to_none=True)
            model.compute_loss(batch)["loss"].backward()
            optimiser.step()
    return members * BATCH * len(data) / (time.perf_counter() - start)


class Stacked:
    """The members as one vmapped network over stacked parameters and buffers."""

    def __init__(self, members: int):
        models = [member(seed, False) for seed in range(members)]  # vmap: contiguous tensors
        self.params, self.buffers = stack_module_state(models)
        self.skeleton = copy.deepcopy(models[0].net).to("meta")
        self.optimiser = torch.optim.Adam(list(self.params.values()), lr=models[0].lr, fused=True)
        self.losses = vmap(self._loss)

    def _loss(self, params, buffers, crops, actions) -> torch.Tensor:
        state = tuple(
            {k.removeprefix("net."): v for k, v in tensors.items() if k.startswith("net.")}
            for tensors in (params, buffers)
        )
        return F.mse_loss(functional_call(self.skeleton, state, (crops,)), actions)

    def step(self, step: list[dict[str, torch.Tensor]]) -> torch.Tensor:
        crops = torch.stack([batch[keys.INPUT] for batch in step])
        actions = torch.stack([batch[keys.ACTION] for batch in step])
        self.optimiser.zero_grad(set_to_none=True)
        losses = self.losses(self.params, self.buffers, crops, actions)
        losses.sum().backward()
        self.optimiser.step()
        return losses.detach()


def stacked(data, members: int) -> float:
    model = Stacked(members)
    start = time.perf_counter()
    for step in data:
        model.step(step)
    return members * BATCH * len(data) / (time.perf_counter() - start)


def check_losses(data, members: int) -> None:
    """The stacked step computes each member's own loss (before any update)."""
    own = torch.stack([member(s, False).compute_loss(b)["loss"] for s, b in enumerate(data[0])])
    together = Stacked(members).step(data[0])
    torch.testing.assert_close(together, own.detach(), rtol=1e-5, atol=1e-6)


def convolution_share(data) -> float:
    """The share of one member's training step spent in convolution kernels."""
    from torch.profiler import profile

    model = member(0, True)
    optimiser = model.configure_optimizers()
    with profile() as prof:
        for step in data[:10]:
            optimiser.zero_grad(set_to_none=True)
            model.compute_loss(step[0])["loss"].backward()
            optimiser.step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    return sum(e.self_cpu_time_total for e in events if e.key in CONVOLUTION_OPS) / total


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=3)
    parser.add_argument("--steps", type=int, default=40, help="timed steps per loop")
    parser.add_argument("--repeats", type=int, default=2, help="alternating rounds; best kept")
    args = parser.parse_args()
    if args.members < 2 or args.steps < 1 or args.repeats < 1:
        parser.error(f"need --members >= 2, --steps and --repeats >= 1, got {vars(args)}")
    data = batches(args.members, args.steps)
    check_losses(data, args.members)
    alone, together = [], []
    for _ in range(args.repeats):  # alternate so drifts in machine speed hit both alike
        alone.append(one_after_another(data, args.members))
        together.append(stacked(data, args.members))
    share = convolution_share(data)
    print(f"{args.members} members, batch {BATCH}, {torch.get_num_threads()} threads, fp32")
    print(f"one after another: {max(alone):8.0f} samples/s")
    print(f"stacked          : {max(together):8.0f} samples/s")
    print(f"convolution kernels: {100 * share:.0f}% of a member's step, so stacking saves at "
          f"most the other {100 * (1 - share):.0f}% (at most {1 / share:.2f}x)")  # fmt: skip
    cap = 1 / share
    budget = min(TRAIN_STACKED_SEEDS, TRAIN_STACKED_SHARE_OF_CAP * cap)
    print(f"budget: {budget:.2f} (the lower of {TRAIN_STACKED_SEEDS:g}x and "
          f"{TRAIN_STACKED_SHARE_OF_CAP:g} of the {cap:.2f}x cap)")  # fmt: skip
    return exit_code([check("stacked / one after another", max(together) / max(alone),
                            budget)])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
