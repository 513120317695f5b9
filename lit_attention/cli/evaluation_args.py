"""The ``evaluate`` and ``robustness`` subcommands' arguments (their calls are in
:mod:`lit_attention.cli.commands`)."""

from __future__ import annotations

from collections.abc import Callable

from lit_attention.cli import commands
from lit_attention.eval.episodes import TEST_DISTRACTORS
from lit_attention.sim.perturb import STRENGTHS, factors_for
from lit_attention.sim.task import TASK_KINDS


def add_evaluate(subcommands, seed: Callable[[str], int]) -> None:
    ev = subcommands.add_parser("evaluate", help="closed-loop evaluation of a checkpoint")
    ev.add_argument("--ckpt", required=True, help="checkpoint written by `fit`")
    ev.add_argument("--data", help="dataset directory (default: the one the model trained on)")
    ev.add_argument("--trajectories", type=int, help="number of test trajectories (default: all)")
    ev.add_argument("--test-distractors", default="dataset", help=", ".join(TEST_DISTRACTORS))
    ev.add_argument(
        "--test-seed", type=seed,
        help="draw fresh test trajectories from this seed (not the dataset's demonstration seed)",
    )  # fmt: skip
    ev.add_argument("--workers", type=int, default=1, help="rollout processes")
    ev.add_argument("--steps", type=int, help="actions per episode (default: the dataset's task)")
    ev.add_argument("--out", required=True, help="where to write result.json")
    ev.add_argument(
        "--films", type=int, default=0,
        help="also record the first K episodes as OUT-STEM_film_NN.gif and .png filmstrips, "
        "with the policy's window or attention drawn",
    )  # fmt: skip
    ev.add_argument("--no-grounding", action="store_true",
                    help="skip the grounding metrics (where the policy looked against the "
                    "target's mask, per step)")  # fmt: skip
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=commands.evaluate)


def add_robustness(subcommands) -> None:
    offered = "; ".join(f"{kind}: {', '.join(factors_for(kind))}" for kind in TASK_KINDS)
    rb = subcommands.add_parser(
        "robustness",
        help="checkpoints under every perturbation factor and strength, with grounding",
        description="Run each checkpoint's test trajectories unperturbed and under each "
        "evaluation-only perturbation at each strength (the same start offsets, so every cell "
        "pairs with the unperturbed one), recording where the policy looked; writes "
        "OUT/RUN/result_FACTOR_sS.json, OUT/robustness.md and OUT/robustness.png.",
    )  # fmt: skip
    rb.add_argument("--ckpt", action="append", required=True,
                    help="a checkpoint written by `fit` (repeat for several)")  # fmt: skip
    rb.add_argument("--factors", nargs="+", help=f"the factors (default: all its task offers; "
                    f"{offered})")  # fmt: skip
    rb.add_argument("--strengths", nargs="+", type=int, default=list(STRENGTHS),
                    help="1 (mild) .. 3 (strong); default all")  # fmt: skip
    rb.add_argument("--trajectories", type=int, default=100,
                    help="test trajectories per cell (at least 1; default 100)")  # fmt: skip
    rb.add_argument("--workers", type=int, default=2, help="rollout processes")
    rb.add_argument("--data", help="dataset directory (default: each checkpoint's own)")
    rb.add_argument("--seed", type=int, default=0, help="the perturbations' own seed")
    rb.add_argument("--out", required=True, help="folder for the cells' results and the table")
    rb.add_argument("--quiet", action="store_true", help="no progress bar")
    rb.set_defaults(func=commands.robustness)
