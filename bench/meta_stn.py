"""Benchmark: a MetaSTN training epoch against a CoordConv 64x48 epoch, and where the meta
step spends its time.

Both epochs run under Lightning on the same dataset in their own precision (MetaSTN fp32,
CoordConv the project default): MetaSTN's (the plain pass over D_train, 40% of the
demonstrations, then one second-order meta step per (D_train, D_meta) pair) against the
CoordConv 64x48 crop network's over its 80% training split. The second epoch of each is
timed (the first warms up). Then the meta step is split into its phases on one batch pair:
the windows (localisation forward and sampling), the inner step (its loss and the gradient
with ``create_graph``), the adapted controller's validation loss, and the backward pass
through the second-order path. Budget (bench/budgets.py): a MetaSTN epoch costs at most
``1 / META_STN_EPOCH`` CoordConv epochs. Exits 1 when the budget is missed, 2 when the
dataset is missing.

    python bench/meta_stn.py [--data data/scene1] [--sampler linearised] [--profile]
"""

from __future__ import annotations

import argparse
import sys
import time

import lightning as L
import torch
from budgets import META_STN_EPOCH, check, exit_code, no_dataset

from callbacks.clock import EpochClock
from datamodules.demonstrations import DemonstrationDataModule
from datamodules.meta import MetaDataModule
from lit_attention import keys
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.models.meta_stn import MetaSTNPolicy
from lit_attention.nn.meta import adapted_parameters
from lit_attention.runs.training import measuring_trainer


def epoch_seconds(model: L.LightningModule, datamodule: L.LightningDataModule) -> float:
    clock = EpochClock()
    trainer = measuring_trainer(model, [clock], max_epochs=2, limit_val_batches=0)
    trainer.fit(model, datamodule=datamodule)
    return clock.seconds[-1]


def meta_phases(policy: MetaSTNPolicy, train: dict, meta: dict, repeats: int) -> dict[str, float]:
    """Seconds of each phase of one meta step, the fastest of ``repeats``."""
    net, loss_fn = policy.net, torch.nn.functional.mse_loss
    best: dict[str, float] = {}
    for _ in range(repeats):
        times = {}
        start = time.perf_counter()
        windows = net.crop(train[keys.INPUT], net.centres(train[keys.INPUT]))
        val_windows = net.crop(meta[keys.INPUT], net.centres(meta[keys.INPUT]))
        times["windows (localisation + sampling)"] = time.perf_counter() - start
        start = time.perf_counter()
        inner = loss_fn(net.controller(windows), train[keys.ACTION])
        adapted = adapted_parameters(net.controller, inner, policy.lr)
        times["inner step (create_graph)"] = time.perf_counter() - start
        start = time.perf_counter()
        predicted = torch.func.functional_call(net.controller, adapted, (val_windows,))
        loss = loss_fn(predicted, meta[keys.ACTION])
        times["adapted validation loss"] = time.perf_counter() - start
        start = time.perf_counter()
        loss.backward()
        times["second-order backward"] = time.perf_counter() - start
        policy.zero_grad(set_to_none=True)
        best = {k: min(v, best.get(k, v)) for k, v in times.items()}
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--sampler", default="linearised", help="bilinear or linearised")
    parser.add_argument("--repeats", type=int, default=3, help="meta steps timed; best kept")
    parser.add_argument("--profile", action="store_true", help="print torch.profiler's table")
    args = parser.parse_args()
    try:
        open_dataset(args.data, verify=False)  # else the DataModule would generate one
    except DatasetError as error:
        return no_dataset(args.data, error)
    torch.manual_seed(0)
    coord = HardAttentionPolicy(64, 48, "coord")
    frames = DemonstrationDataModule(root=args.data)
    frames.use(coord.data_request())
    coord_seconds = epoch_seconds(coord, frames)
    policy = MetaSTNPolicy(sampler=args.sampler)
    meta = MetaDataModule(root=args.data)
    meta.use(policy.data_request())
    meta_seconds = epoch_seconds(policy, meta)
    print(
        f"{torch.get_num_threads()} threads; epoch seconds: CoordConv 64x48 "
        f"{coord_seconds:.1f}, MetaSTN ({args.sampler}) {meta_seconds:.1f}: "
        f"{meta_seconds / coord_seconds:.1f}x"
    )
    epoch = meta.train_dataloader()
    train_batch, meta_batch = next(iter(epoch.pair_train)), next(iter(epoch.meta))
    phases = meta_phases(policy.train(), train_batch, meta_batch, args.repeats)
    total = sum(phases.values())
    print(f"one meta step, batch {len(train_batch[keys.ACTION])}: {total * 1000:.0f} ms")
    for name, seconds in phases.items():
        print(f"  {name:36s} {seconds * 1000:7.1f} ms  {seconds / total:5.1%}")
    if args.profile:
        with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
            meta_phases(policy, train_batch, meta_batch, 1)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))
    return exit_code([check("CoordConv 64x48 epoch / MetaSTN epoch", coord_seconds / meta_seconds,
                            META_STN_EPOCH)])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
