"""Benchmark: batch-1 CPU latency of `act(obs)` against a bare forward pass, for every model.

``act`` is what rollouts call: preprocessing of one raw observation, then the forward pass in
fp32. The bare forward is ``policy(batch)`` under ``torch.no_grad`` on the tensors that
``observation_inputs(obs, policy.input_spec)`` produced once, beforehand. Both are timed
interleaved on one real observation (from ``make_env(Task())``), medians kept, with the
number of torch threads reported; the thesis reports 3-11 ms per image on a GTX 1080
(table 9.6). Budget (bench/budgets.py), per model: bare forward ms / act ms at least 0.4 (act
costs at most 2.5x the forward it wraps); the relative baseline, whose forward is a 0.04 ms
MLP, is shown but not budgeted. Prints an ``ok`` / ``MISSED`` line per model and
exits 1 when one is missed.

Beside them, for information: the same ``act`` step with the forward pass under bf16 autocast,
and how far its action is from fp32's (largest component difference over the largest fp32
component): the measurement behind keeping rollouts in fp32 (docs/performance.md).

    python bench/inference.py [--repeats 200] [--models attention_coord_32x24 ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import numpy as np
import torch
from budgets import INFERENCE_ACT, check, exit_code

from lit_attention.models.baselines import FullImagePolicy, RelativeBaseline
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.preprocess import observation_inputs
from lit_attention.sim.scenes import EpisodeSpec
from lit_attention.sim.task import Task, make_env

UNBUDGETED = ("relative_baseline",)
"""Its forward pass is a 5K-parameter MLP of about 0.04 ms, so reading the six pose numbers
out of the observation dominates ``act`` whatever it does; its rollout step is rendering."""

MODELS = {
    "relative_baseline": RelativeBaseline,
    **{
        f"full_{w}x{h}{'_coord' if c else ''}": (lambda w=w, h=h, c=c: FullImagePolicy(w, h, c))
        for w, h in ((128, 96), (64, 48), (32, 24))
        for c in (False, True)
    },
    **{
        f"attention_{e}_{w}x{h}": (lambda w=w, h=h, e=e: HardAttentionPolicy(w, h, e))
        for w, h in ((64, 48), (32, 24))
        for e in ("v1", "v2", "tile", "coord")
    },
}


def batch_of(policy, obs: dict) -> dict[str, torch.Tensor]:
    """The network inputs of ``obs``, as a batch of one."""
    inputs = observation_inputs(obs, policy.input_spec)
    return {k: torch.from_numpy(v) for k, v in inputs.items()}


@torch.no_grad()
def act_bf16(policy, obs: dict) -> np.ndarray:
    """``policy.act`` with the forward pass under bf16 autocast."""
    with torch.autocast("cpu", dtype=torch.bfloat16):
        return policy(batch_of(policy, obs))[0].double().numpy()


def latencies_ms(steps: list[Callable[[], object]], repeats: int) -> list[float]:
    """Median milliseconds of each step, called in turn ``repeats`` times after a warm-up
    (interleaved, so drifts in machine speed hit every step alike)."""
    for _ in range(10):
        for step in steps:
            step()
    times = [[] for _ in steps]
    for _ in range(repeats):
        for step, samples in zip(steps, times, strict=True):
            start = time.perf_counter()
            step()
            samples.append(time.perf_counter() - start)
    return [1000 * float(np.median(samples)) for samples in times]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    args = parser.parse_args()
    with make_env(Task()) as env:
        obs = env.reset(EpisodeSpec((0.1, -0.1, 0.0, 0.05, 0.0, 0.3)))
    print(f"torch threads: {torch.get_num_threads()}")
    print(
        f"{'model':24s} {'act ms':>8s} {'bare ms':>8s} {'bare/act':>9s} {'bf16 ms':>8s} "
        f"{'bf16 action error':>18s}"
    )
    ratios = {}
    for name in args.models:
        torch.manual_seed(0)
        policy = MODELS[name]().eval()
        fp32, bf16 = policy.act(obs), act_bf16(policy, obs)
        error = np.abs(bf16 - fp32).max() / np.abs(fp32).max()
        batch = batch_of(policy, obs)  # preprocessed once, outside the bare forward's timing

        @torch.no_grad()
        def bare(policy=policy, batch=batch):
            return policy(batch)

        act_ms, bare_ms, bf16_ms = latencies_ms(
            [lambda p=policy: p.act(obs), bare, lambda p=policy: act_bf16(p, obs)], args.repeats
        )
        if name not in UNBUDGETED:
            ratios[name] = bare_ms / act_ms
        print(
            f"{name:24s} {act_ms:8.2f} {bare_ms:8.2f} {bare_ms / act_ms:9.2f} {bf16_ms:8.2f} "
            f"{100 * error:17.2f}%",
            flush=True,
        )
    return exit_code(
        check(f"inference {name} bare forward / act", ratio, INFERENCE_ACT)
        for name, ratio in ratios.items()
    )


if __name__ == "__main__":
    sys.exit(main())
