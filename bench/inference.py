"""Benchmark: batch-1 CPU latency of `act(obs)` (preprocessing + forward) for every model.

The thesis reports 3-11 ms per image on a GTX 1080 (table 9.6). Median over repeated calls on
one real observation, with the number of torch threads reported. Beside the fp32 ``act``
(what rollouts use), the same step with the forward pass under bf16 autocast, and how far its
action is from fp32's (largest component difference over the largest fp32 component): the
measurement behind keeping rollouts in fp32 (README, Performance).

    python bench/inference.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from lit_attention.models.baselines import FullImagePolicy, RelativeBaseline
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.preprocess import observation_inputs
from lit_attention.sim.env import ReachingEnv
from lit_attention.sim.scenes import EpisodeSpec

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


@torch.no_grad()
def act_bf16(policy, obs: dict) -> np.ndarray:
    """``policy.act`` with the forward pass under bf16 autocast."""
    inputs = observation_inputs(obs, policy.input_spec)
    batch = {k: torch.from_numpy(v) for k, v in inputs.items()}
    with torch.autocast("cpu", dtype=torch.bfloat16):
        return policy(batch)[0].double().numpy()


def latency_ms(act, obs: dict, repeats: int) -> float:
    for _ in range(10):
        act(obs)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        act(obs)
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    with ReachingEnv("scene1") as env:
        obs = env.reset(EpisodeSpec((0.1, -0.1, 0.0, 0.05, 0.0, 0.3)))
    print(f"torch threads: {torch.get_num_threads()}")
    print(f"{'model':24s} {'fp32 ms':>8s} {'bf16 ms':>8s} {'bf16 action error':>18s}")
    for name, make in MODELS.items():
        torch.manual_seed(0)
        policy = make().eval()
        fp32, bf16 = policy.act(obs), act_bf16(policy, obs)
        error = np.abs(bf16 - fp32).max() / np.abs(fp32).max()
        fp32_ms = latency_ms(policy.act, obs, args.repeats)
        bf16_ms = latency_ms(lambda o, p=policy: act_bf16(p, o), obs, args.repeats)
        print(f"{name:24s} {fp32_ms:8.2f} {bf16_ms:8.2f} {100 * error:17.2f}%")


if __name__ == "__main__":
    main()
