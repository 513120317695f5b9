"""Benchmark: the cost of closed-loop validation rollouts after every epoch, in s per epoch.

For two families (CoordConv 32x24 hard attention and the full 128x96 image), ``Trainer.fit``
runs ``max_epochs=3`` on the DataModule at ``--data`` in the family's default precision
(``lit_attention.common.precision``), once without rollouts and once with
``RolloutEvaluation(every_n_epochs=1, episodes=N, workers=2, log_media=False)`` for each N in
``--episodes``. An epoch is timed from ``on_train_epoch_start`` to ``on_train_epoch_end``,
which Lightning calls after the validation loop and the rollouts, so it holds training,
validation and rollouts (not the trainer's set-up). Epochs 2 and 3 are averaged; the first
rolled-out epoch also starts the worker pool, and what it costs beyond the first epoch
without rollouts (which pays its own warm-up) is reported as ``first extra``.

Budget (bench/budgets.py): with the default 10 episodes an epoch of CoordConv 32x24 takes at
most 3x one without rollouts (checked as without / with >= 1/3). Prints an ``ok`` / ``MISSED``
line and exits 1 when it is missed, or 2 with a one-line error when the dataset is missing.
The budget is only checked when 10 is among ``--episodes`` and ``--max-batches`` is not set.

    python bench/epoch_rollouts.py [--data data/scene1] [--episodes 10 20] [--max-batches B]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import logging
import statistics
import sys
import warnings
from collections.abc import Callable

import lightning as L
import torch
from budgets import EPOCH_ROLLOUT_OVERHEAD, check, exit_code, no_dataset

from callbacks.clock import EpochClock
from callbacks.rollout import RolloutEvaluation
from datamodules.demonstrations import DemonstrationDataModule
from lit_attention.common.precision import default_precision
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.models.base import BasePolicy
from lit_attention.models.baselines import FullImagePolicy
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.runs.training import measuring_trainer

EPOCHS = 3  # the first warms up (and starts the rollout pool); the later two are averaged
WORKERS = 2  # configs/base.yaml
BUDGET_EPISODES = 10  # configs/base.yaml; the budgeted setting
BUDGET_FAMILY = "attention_coord_32x24"

FAMILIES: dict[str, Callable[[], BasePolicy]] = {
    "attention_coord_32x24": lambda: HardAttentionPolicy(32, 24, "coord"),
    "full_128x96": lambda: FullImagePolicy(128, 96),
}


def epoch_seconds(
    make: Callable[[], BasePolicy], data: str, episodes: int, max_batches: int | None
) -> list[float]:
    """Seconds of each of the ``EPOCHS`` epochs of one fit (``episodes`` 0: no rollouts)."""
    torch.manual_seed(0)
    model = make()
    datamodule = DemonstrationDataModule(root=data)
    datamodule.use(model.data_request())  # what the CLI wires
    timer = EpochClock()
    callbacks: list[L.Callback] = []
    if episodes:
        callbacks.append(
            RolloutEvaluation(
                every_n_epochs=1, episodes=episodes, workers=WORKERS, log_media=False,
                data_root=data,
            )
        )  # fmt: skip
    trainer = measuring_trainer(
        model, [*callbacks, timer], max_epochs=EPOCHS, limit_train_batches=max_batches
    )
    with contextlib.redirect_stdout(io.StringIO()):  # the callback's per-epoch success lines
        trainer.fit(model, datamodule=datamodule)
    if len(timer.seconds) != EPOCHS:
        raise RuntimeError(f"expected {EPOCHS} timed epochs, got {len(timer.seconds)}")
    return timer.seconds


def measure(
    name: str, data: str, episode_counts: list[int], max_batches: int | None
) -> dict[int, float]:
    """Print the family's rows; the with / without ratio of each episode count."""
    make = FAMILIES[name]
    precision, _ = default_precision("cpu", type(make()))
    base = epoch_seconds(make, data, 0, max_batches)
    base_mean = statistics.mean(base[1:])
    print(f"{name:22s} {precision:>10s} {'none':>8s} {base_mean:9.2f} {'-':>9s} {'-':>6s} "
          f"{'-':>9s}   (first epoch {base[0]:.2f})", flush=True)  # fmt: skip
    ratios = {}
    for episodes in episode_counts:
        seconds = epoch_seconds(make, data, episodes, max_batches)
        mean = statistics.mean(seconds[1:])
        first_extra = (seconds[0] - mean) - (base[0] - base_mean)
        ratios[episodes] = mean / base_mean
        print(
            f"{name:22s} {precision:>10s} {episodes:8d} {mean:9.2f} {mean - base_mean:9.2f} "
            f"{ratios[episodes]:5.2f}x {first_extra:9.2f}   (first epoch {seconds[0]:.2f})",
            flush=True,
        )
    return ratios


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--episodes", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    parser.add_argument(
        "--max-batches", type=int, default=None,
        help="limit_train_batches, for a quick trial (the budget is then not checked)",
    )  # fmt: skip
    args = parser.parse_args()
    logging.getLogger("lightning.pytorch").setLevel(logging.WARNING)  # keep the table together
    warnings.filterwarnings("ignore", module="lightning")
    if min(args.episodes) < 1:
        parser.error("--episodes must be at least 1")
    try:
        open_dataset(args.data, verify=False)  # else the DataModule would generate one
    except DatasetError as error:
        return no_dataset(args.data, error)
    batches = "all" if args.max_batches is None else args.max_batches
    print(
        f"{EPOCHS} epochs per fit, epochs 2-{EPOCHS} averaged; {WORKERS} rollout workers; "
        f"{torch.get_num_threads()} torch threads; train batches per epoch: {batches}"
    )
    print(
        f"{'family':22s} {'precision':>10s} {'episodes':>8s} {'s/epoch':>9s} {'overhead':>9s} "
        f"{'ratio':>6s} {'1st extra':>9s}   (overhead = s/epoch with - without; ratio = "
        "with / without; 1st extra = first rolled-out epoch's extra s)",
        flush=True,
    )
    ratios = {name: measure(name, args.data, args.episodes, args.max_batches)
              for name in args.families}  # fmt: skip
    results = []
    budgeted = ratios.get(BUDGET_FAMILY, {}).get(BUDGET_EPISODES)
    if budgeted is None or args.max_batches is not None:
        print(f"budget not checked: it needs {BUDGET_FAMILY} at {BUDGET_EPISODES} episodes on "
              "full epochs (no --max-batches)")  # fmt: skip
    else:
        print(f"{BUDGET_FAMILY} at {BUDGET_EPISODES} episodes: {budgeted:.2f}x the epoch "
              f"without rollouts (budget <= {1 / EPOCH_ROLLOUT_OVERHEAD:.1f}x)")  # fmt: skip
        results.append(
            check(
                f"epoch rollouts {BUDGET_FAMILY}, {BUDGET_EPISODES} episodes, without / with",
                1 / budgeted,
                EPOCH_ROLLOUT_OVERHEAD,
            )
        )
    return exit_code(results)


if __name__ == "__main__":
    sys.exit(main())
