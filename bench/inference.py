"""Benchmark: batch-1 CPU latency of `act(obs)` (preprocessing + forward) for every model.

The thesis reports 3-11 ms per image on a GTX 1080 (table 9.6). Median over repeated calls on
one real observation, with the number of torch threads reported.

    python bench/inference.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from lit_attention.models.baselines import FullImagePolicy, RelativeBaseline
from lit_attention.models.hard_attention import HardAttentionPolicy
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


def latency_ms(policy, obs: dict, repeats: int) -> float:
    for _ in range(10):
        policy.act(obs)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        policy.act(obs)
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    with ReachingEnv("scene1") as env:
        obs = env.reset(EpisodeSpec((0.1, -0.1, 0.0, 0.05, 0.0, 0.3)))
    print(f"torch threads: {torch.get_num_threads()}")
    for name, make in MODELS.items():
        policy = make().eval()
        print(f"{name:24s} {latency_ms(policy, obs, args.repeats):6.2f} ms")


if __name__ == "__main__":
    main()
