"""Benchmark: the robustness suite's cost against plain ``evaluate`` of as many episodes.

One checkpoint runs the whole suite (``run_robustness``: unperturbed, then every factor its
task offers at every strength, with grounding) on ``--trajectories`` test trajectories per
cell with two workers; the same checkpoint's plain evaluation (no perturbation, no grounding)
of those trajectories is timed in the same run, after the suite (the faster of two), and
multiplied by the cell count. Budget (bench/budgets.py): the suite costs at most 1.2x the
plain evaluations of its episodes, so perturbing and grounding add little beyond the rollouts
themselves. Prints an ``ok`` / ``MISSED`` line and exits 1 when the budget is missed, or 2
with a one-line error when the checkpoint is missing.

    python bench/robustness.py --ckpt RUN/checkpoints/best-EPOCH.ckpt [--trajectories 100]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from budgets import ROBUSTNESS_OVERHEAD, check, exit_code

from lit_attention.runs.evaluation import evaluate_checkpoint
from lit_attention.runs.robustness import plan_cells, run_robustness
from lit_attention.sim.perturb import STRENGTHS

WORKERS = 2  # the setting: two rollout workers


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ckpt", required=True, help="a checkpoint written by `fit`")
    parser.add_argument("--trajectories", type=int, default=100, help="test trajectories a cell")
    parser.add_argument("--factors", nargs="+", help="a subset of the factors (default: all)")
    args = parser.parse_args()
    if not Path(args.ckpt).is_file():
        print(f"error: no checkpoint at {args.ckpt}; train one with lit-attention fit",
              file=sys.stderr)  # fmt: skip
        return 2
    with tempfile.TemporaryDirectory() as out:
        cells = len(plan_cells([Path(args.ckpt)], args.factors, STRENGTHS, Path(out)))
        start = time.perf_counter()
        run_robustness([args.ckpt], out, factors=args.factors, trajectories=args.trajectories,
                       workers=WORKERS, log=lambda line: None, quiet=True)  # fmt: skip
        suite = time.perf_counter() - start
    plain = []
    for _ in range(2):  # twice, the faster kept: the first may pay for cold caches
        start = time.perf_counter()
        evaluate_checkpoint(args.ckpt, trajectories=args.trajectories, workers=WORKERS, out=None,
                            grounding=False)  # fmt: skip
        plain.append(time.perf_counter() - start)
    baseline = cells * min(plain)
    print(
        f"{cells} cells x {args.trajectories} trajectories, {WORKERS} workers: suite "
        f"{suite:.0f} s, plain evaluate {min(plain):.1f} s a cell ({baseline:.0f} s for all)"
    )
    return exit_code([check("plain evaluate / robustness suite", baseline / suite,
                            1 / ROBUSTNESS_OVERHEAD)])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
