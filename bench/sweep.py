"""Benchmark: wall time of a window-size sweep with two local workers against one.

Both sweeps run the same trials (the same window sizes, enqueued before the sampler is asked)
of the CoordConv crop net on the same dataset for ``--epochs`` epochs each, on a fresh journal
study; the ratio is one worker's wall time over two workers'. Budget (bench/budgets.py): two
workers at least 1.2x one on this 2-core machine, where one worker already convolves on both
cores and two overlap the trials' single-threaded set-up. Exits 1 when it is missed, 2 when the
dataset is missing.

    python bench/sweep.py [--data data/scene1] [--trials 6] [--epochs 3]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from budgets import SWEEP_TWO_WORKERS, check, exit_code, no_dataset

from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.runs.sweeps import run_sweep

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/attention_coord_32x24.yaml"
OFFSETS = [(0.1, 0.2), (0.5, 0.5), (0.0, 0.0), (0.3, 0.7), (0.2, 0.1), (0.4, 0.3), (0.05, 0.4),
           (0.25, 0.25)]  # fmt: skip


def sweep_seconds(data: str, out: Path, trials: int, epochs: int, workers: int) -> float:
    override = out.with_suffix(".yaml")
    override.write_text(
        f"data:\n  init_args:\n    root: {data}\ntrainer:\n  max_epochs: {epochs}\n"
    )
    enqueue = [{"width_offset": w, "height_offset": h} for w, h in OFFSETS[:trials]]
    start = time.perf_counter()
    run_sweep(
        "window-size", CONFIG, out, trials=trials, workers=workers, evaluate=False,
        fit_args=["--config", str(override)], enqueue=enqueue, log=lambda line: None,
    )  # fmt: skip
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--trials", type=int, default=6, choices=range(1, len(OFFSETS) + 1))
    parser.add_argument("--epochs", type=int, default=3)
    args = parser.parse_args()
    try:
        open_dataset(args.data, verify=False)
    except DatasetError as error:
        return no_dataset(args.data, error)
    with tempfile.TemporaryDirectory() as tmp:
        one = sweep_seconds(args.data, Path(tmp) / "one", args.trials, args.epochs, workers=1)
        two = sweep_seconds(args.data, Path(tmp) / "two", args.trials, args.epochs, workers=2)
    print(f"{args.trials} trials of {args.epochs} epochs: 1 worker {one:.1f} s, "
          f"2 workers {two:.1f} s")  # fmt: skip
    return exit_code([check("sweep 1 worker / 2 workers wall time", one / two, SWEEP_TWO_WORKERS)])


if __name__ == "__main__":
    sys.exit(main())
