"""Benchmark: training samples/s of each family under the precision policy, against fp32.

For every family, three loops train the same network on the same in-memory tensors (the
DataModule's training split, batch 32), alternating for ``--repeats`` rounds, best kept:

- ``fp32``: a bare PyTorch loop as one would first write it: fp32, contiguous tensors, the
  default Adam;
- ``project``: a bare loop doing what the project does: ``torch.autocast`` in bfloat16 where
  the family's default precision is bf16, the network and its inputs channels-last, fused
  Adam;
- ``lightning``: ``Trainer.fit`` with the default precision of ``lit_attention.common.precision``
  (its epochs timed, not the trainer's set-up).

Budgets (bench/budgets.py, keyed by what the CPU computes bf16 with, which the benchmark
prints): Lightning at least 3x / 2.2x / 0.9x the fp32 loop for the full 128x96 image and 1.5x /
1.3x / 0.9x for CoordConv 32x24 hard attention (AMX / AVX-512 BF16 / no native bf16); at
least 0.9x the project's bare loop for every CNN family (the Lightning loop adds no cost of
its own); and, on a CPU with native bf16, each family's default precision at least 0.95x the
other one in the project's loop (else the policy chose the slower). Prints an ``ok`` /
``MISSED`` line per budget and exits 1 when one is missed; exits 2 with a one-line error when
the dataset is missing.

    python bench/train.py [--data data/scene1] [--repeats 3] [--families full_128x96 ...]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch
from budgets import (
    NO_NATIVE_BF16,
    TRAIN_OVERHEAD,
    TRAIN_PRECISION_CHOICE,
    TRAIN_SPEEDUP,
    check,
    cpu_tier,
    exit_code,
    no_dataset,
)

from callbacks.clock import EpochClock
from datamodules.demonstrations import DemonstrationDataModule
from datamodules.samplers import batch_loader
from lit_attention.common.precision import BF16_MIXED, default_precision
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.models.base import BasePolicy
from lit_attention.models.baselines import (
    FullImagePolicy,
    RelativeBaseline,
    ResNetSpatialSoftmaxPolicy,
)
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.runs.training import measuring_trainer


@dataclass(frozen=True)
class Family:
    make: Callable[[bool], BasePolicy]  # channels_last -> a fresh policy
    batches: int  # timed batches per loop: a few seconds each
    speedup_budget: bool = False  # Lightning / bare fp32, by the CPU (budgets.TRAIN_SPEEDUP)
    # Lightning / bare bf16 loop. Not for the relative baseline: its whole step is about a
    # millisecond, so Lightning's fixed per-step cost dominates (its training takes seconds).
    overhead_budget: float | None = TRAIN_OVERHEAD


FAMILIES = {
    "relative_baseline": Family(
        lambda channels_last: RelativeBaseline(), batches=130, overhead_budget=None
    ),
    "attention_coord_32x24": Family(
        lambda cl: HardAttentionPolicy(32, 24, "coord", channels_last=cl),
        batches=130,
        speedup_budget=True,
    ),
    "attention_coord_64x48": Family(
        lambda cl: HardAttentionPolicy(64, 48, "coord", channels_last=cl), batches=60
    ),
    "full_128x96": Family(
        lambda cl: FullImagePolicy(128, 96, channels_last=cl),
        batches=20,
        speedup_budget=True,
    ),
    "resnet18_spatial_softmax": Family(
        lambda cl: ResNetSpatialSoftmaxPolicy(128, 96, channels_last=cl), batches=10
    ),
    "full_128x96_coord": Family(
        lambda cl: FullImagePolicy(128, 96, coord=True, channels_last=cl), batches=20
    ),
}


def bare_loop(model, optimiser, loader, batches: int, bf16: bool) -> float:
    """Samples/s of ``batches`` training steps after a short warm-up."""
    model.train()
    stream = itertools.cycle(loader)
    samples, start = 0, 0.0
    for step in range(batches + 5):
        if step == 5:  # warm-up: allocator, oneDNN kernels
            samples, start = 0, time.perf_counter()
        batch = next(stream)
        optimiser.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = model.compute_loss(batch)["loss"]
        loss.backward()
        optimiser.step()
        samples += len(batch["action"])
    return samples / (time.perf_counter() - start)


def lightning_loop(model, datamodule, batches: int, precision: str) -> float:
    clock = EpochClock()
    trainer = measuring_trainer(
        model, [clock], max_epochs=2, limit_train_batches=batches, limit_val_batches=0
    )
    trainer.fit(model, datamodule=datamodule)
    return clock.rates()[-1]  # the first epoch warms up like the bare loops' warm-up


def measure(name: str, family: Family, data: str, repeats: int) -> list[bool]:
    """Print the family's row of rates, then check its budgets; the checks' results."""
    datamodule = DemonstrationDataModule(root=data)
    datamodule.prepare_data()
    datamodule.use(family.make(True).data_request())
    datamodule.setup("fit")
    loader = batch_loader(datamodule.split("train"), datamodule.batch_size, shuffle=True)
    precision, _ = default_precision("cpu", type(family.make(True)))
    fp32, project, other, lit = [], [], [], []
    native_bf16 = cpu_tier() != NO_NATIVE_BF16
    for _ in range(repeats):  # alternate so drifts in machine speed hit all three alike
        torch.manual_seed(0)
        plain = family.make(False)  # contiguous, the default (unfused) Adam
        optimiser = torch.optim.Adam(plain.parameters(), lr=plain.lr)
        fp32.append(bare_loop(plain, optimiser, loader, family.batches, bf16=False))
        model = family.make(True)
        bf16_loop = precision == BF16_MIXED  # the project's own path, in its own precision
        optimiser = model.configure_optimizers()
        project.append(bare_loop(model, optimiser, loader, family.batches, bf16_loop))
        if native_bf16:  # the same loop in the precision the policy did not choose
            model = family.make(True)
            optimiser = model.configure_optimizers()
            other.append(bare_loop(model, optimiser, loader, family.batches, not bf16_loop))
        lit.append(lightning_loop(family.make(True), datamodule, family.batches, precision))
    fp32_rate, project_rate, lit_rate = max(fp32), max(project), max(lit)
    speedup, overhead = lit_rate / fp32_rate, lit_rate / project_rate
    speedup_budget = TRAIN_SPEEDUP[name][cpu_tier()] if family.speedup_budget else None
    budgets = f"{speedup_budget or '-'}/{family.overhead_budget or '-'}"
    print(
        f"{name:22s} {precision:>10s} {fp32_rate:8.0f} {project_rate:8.0f} {lit_rate:10.0f} "
        f"{speedup:7.2f}x {overhead:9.2f} {budgets:>8s}",
        flush=True,
    )
    results = []
    if speedup_budget is not None:
        results.append(check(f"train {name} speed-up", speedup, speedup_budget))
    if other:  # the default precision must be the faster one for this family
        choice = project_rate / max(other)
        results.append(check(f"train {name} {precision} / the other precision", choice,
                             TRAIN_PRECISION_CHOICE))  # fmt: skip
    if family.overhead_budget is not None:
        results.append(check(f"train {name} overhead", overhead, family.overhead_budget))
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--repeats", type=int, default=3, help="alternating rounds; best kept")
    parser.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    args = parser.parse_args()
    try:
        open_dataset(args.data, verify=False)  # else the DataModule would generate one
    except DatasetError as error:
        return no_dataset(args.data, error)
    precision, reason = default_precision("cpu")
    print(f"precision {precision}: {reason}; {torch.get_num_threads()} threads, batch 32; "
          f"budgets for a CPU with {cpu_tier()}")  # fmt: skip
    print(
        f"{'family':22s} {'precision':>10s} {'fp32':>8s} {'project':>8s} {'lightning':>10s} "
        f"{'speedup':>8s} {'overhead':>9s} {'budgets':>8s}   (samples/s; speedup = lightning / "
        "fp32, overhead = lightning / project loop)"
    )
    return exit_code(
        result
        for name in args.families
        for result in measure(name, FAMILIES[name], args.data, args.repeats)
    )


if __name__ == "__main__":
    sys.exit(main())
