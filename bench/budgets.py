"""The budgets of the benchmarks in bench/, in one place, and how a benchmark reports them.

Every budget is a ratio that must be at least the constant below (larger is better). A
benchmark calls :func:`check` for each measured ratio, which prints one ``ok`` or ``MISSED``
line with the budget's name, the ratio and the budget, and ends with
``sys.exit(exit_code(results))``: 0 when every budget was met, 1 when one was missed.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from pathlib import Path

from lit_attention.data.cache import partial_path

# bench/generate.py: images/s of `generate`.
GENERATE_ONE_WORKER = 0.8  # one worker / the bare render loop
GENERATE_TWO_WORKERS = 1.6  # two workers / one worker

# bench/rollout.py: closed-loop steps/s of RolloutRunner.
ROLLOUT_ONE_WORKER = 0.85  # one worker (inline) / the bare render + forward loop
ROLLOUT_TWO_WORKERS = 1.6  # two workers (processes) / one worker

# bench/inference.py: batch-1 latency, bare forward ms / act(obs) ms, for every model
# (act, with its preprocessing and conversions, costs at most 2.5x the forward pass itself).
INFERENCE_ACT = 0.4

# What the CPU computes bf16 with decides what the precision policy can gain, so the budgets
# that depend on it are keyed by it (cpu_tier(): printed by the benchmarks that use it).
AMX, AVX512_BF16, NO_NATIVE_BF16 = "amx", "avx512_bf16", "no native bf16"

# bench/train.py: training samples/s, Lightning / a bare fp32 loop ("speed-up") for two
# families, and Lightning / the project's own bare loop ("overhead") for every CNN family.
# AMX: as first measured; AVX-512 BF16 without AMX: measured 1.47x (CoordConv 32x24) and 2.6x
# (full image) on one such CPU, 2.10x for the crop on another, so a margin below both; no
# native bf16: fp32 on both sides, the speed-up is only channels-last and fused Adam.
TRAIN_SPEEDUP = {
    "attention_coord_32x24": {AMX: 1.5, AVX512_BF16: 1.3, NO_NATIVE_BF16: 0.9},
    "full_128x96": {AMX: 3.0, AVX512_BF16: 2.2, NO_NATIVE_BF16: 0.9},
}
TRAIN_OVERHEAD = 0.9
# bench/train.py on a CPU with native bf16: the project's loop in the family's default
# precision / the same loop in the other one; below 0.95 the default precision is the slower.
TRAIN_PRECISION_CHOICE = 0.95

# bench/stacked_seeds.py: samples/s of three CoordConv 32x24 seeds trained in one stacked
# (vmapped) step / trained one after another. Stacking saves only what is not convolution, so
# the target is 2x or, where the convolutions' share caps it lower (fp32 on a CPU without
# AMX: measured unreachable), 80% of that cap: the benchmark fails only when stacking is slow.
TRAIN_STACKED_SEEDS = 2.0
TRAIN_STACKED_SHARE_OF_CAP = 0.8

# bench/sequences.py: Soft Context training, Lightning / a bare loop over the same padded
# whole-demonstration batches (the sequence DataModule and the LSTM step add no cost).
TRAIN_SEQUENCE_OVERHEAD = 0.9

# bench/epoch_rollouts.py: seconds per epoch without rollouts / with the default 10 validation
# episodes (2 workers) for CoordConv 32x24: an epoch with rollouts costs at most 3x one without.
EPOCH_ROLLOUT_OVERHEAD = 1 / 3

# bench/sweep.py: wall time of the same window-size trials with one local worker / two. One
# worker already convolves on both cores; two overlap each trial's single-threaded set-up
# (reading and cropping the dataset): measured 1.36 on this 2-core machine.
SWEEP_TWO_WORKERS = 1.2

# bench/meta_stn.py: seconds of a CoordConv 64x48 training epoch / of a MetaSTN epoch (its
# plain pass and second-order meta steps) on Scene 1: MetaSTN costs at most 15 such epochs.
META_STN_EPOCH = 1 / 15

# bench/robustness.py: plain `evaluate` of a checkpoint / the robustness suite over as many
# episodes (every factor and strength, with grounding): the suite costs at most 1.2x (issue).
ROBUSTNESS_OVERHEAD = 1.2

MISSED_EXIT = 1  # a budget was missed
NO_DATA_EXIT = 2  # the benchmark's dataset is missing or unreadable


def cpu_tier() -> str:
    """``amx``, ``avx512_bf16`` or ``no native bf16``: what this CPU computes bf16 with."""
    from lit_attention.common.precision import native_bf16_features

    features = native_bf16_features()
    if "amx_bf16" in features:
        return AMX
    return AVX512_BF16 if features else NO_NATIVE_BF16


def check(name: str, ratio: float, budget: float) -> bool:
    """Whether ``ratio`` meets ``budget`` (``ratio >= budget``); prints one line saying so."""
    met = ratio >= budget
    status = "ok" if met else "MISSED"
    print(f"{status:6s} {name}: {ratio:.2f} (budget >= {budget:.2f})", flush=True)
    return met


def exit_code(results: Iterable[bool]) -> int:
    """0 when every check passed, else 1 (after a line counting the misses)."""
    results = list(results)
    missed = results.count(False)
    if missed:
        print(f"{missed} of {len(results)} budgets missed", flush=True)
        return MISSED_EXIT
    print(f"all {len(results)} budgets met", flush=True)
    return 0


def no_dataset(root: str | Path, error: Exception) -> int:
    """Report a missing or unreadable dataset in one line (on stderr); returns exit code 2."""
    root = Path(root)
    if root.exists() or partial_path(root).exists():
        message = str(error)  # damaged, unfinished or outdated: the library says how to fix it
    else:
        message = (
            f"no dataset at {root}; create it with: "
            f"lit-attention generate --scene scene1 --out {root} (or the --task and --scene "
            "the benchmark should measure)"
        )
    print(f"error: {message}", file=sys.stderr)
    return NO_DATA_EXIT
