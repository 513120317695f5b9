"""How well a policy agrees with the expert on the states it visits itself (never the test set).

Rolls the checkpoint out on validation episodes (seed 7 by default), labels every visited
frame with the expert (the DAgger relabelling, :func:`lit_attention.eval.relabel.collect`),
and prints, per band of distance to the target point, the policy's speed as a fraction of the
expert's (the ratio of mean |v|), the cosine between the two velocities and the frames:

    python docs/agreement.py --ckpt RUN/checkpoints/best-epoch=N.ckpt [--episodes 50]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from lit_attention import keys
from lit_attention.common.checkpoints import read_checkpoint
from lit_attention.data.cache import open_dataset
from lit_attention.eval.episodes import validation_episodes
from lit_attention.eval.relabel import collect
from lit_attention.models.base import policy_from_checkpoint
from lit_attention.sim.scenes import get_scene

BANDS_M = (0.0, 0.03, 0.11, 0.3, np.inf)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", required=True)
    parser.add_argument("--data", help="dataset (default: the checkpoint's)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=7, help="validation episodes' seed")
    args = parser.parse_args()
    checkpoint = read_checkpoint(args.ckpt)
    policy = policy_from_checkpoint(checkpoint)
    dataset = open_dataset(args.data or checkpoint["datamodule_hyper_parameters"]["root"])
    episodes = validation_episodes(dataset, args.episodes, args.seed)
    demos, rollouts = collect(policy, dataset.task, episodes, beta=0.0, seed=args.seed)
    predicted, expert, distance = [], [], []
    target = get_scene(dataset.scene).target_point()
    for demo in demos:
        policy.reset()
        for t in range(len(demo[keys.ACTION]) - 1):  # the frames the policy acted on
            obs = {k: demo[k][t] for k in (keys.IMAGE, keys.TARGET_PIXEL, keys.RELATIVE_POSE)}
            with torch.no_grad():
                predicted.append(policy.act(obs))
            expert.append(demo[keys.ACTION][t])
            distance.append(np.linalg.norm(demo[keys.CAMERA_POSE][t, :3] - target))
    predicted, expert, distance = map(np.asarray, (predicted, expert, distance))
    success = np.mean([r["success"] for r in rollouts])
    print(f"{args.ckpt}: {len(demos)} validation episodes, success {success:.2f}")
    print("band (cm)    frames  speed ratio  cosine  horizontal speed ratio")
    for low, high in zip(BANDS_M[:-1], BANDS_M[1:], strict=True):
        rows = (distance >= low) & (distance < high)
        if not rows.any():
            continue
        p, e = predicted[rows, :3], expert[rows, :3]
        ratio = np.linalg.norm(p, axis=1).mean() / max(np.linalg.norm(e, axis=1).mean(), 1e-9)
        horizontal = np.linalg.norm(p[:, :2], axis=1).mean() / max(
            np.linalg.norm(e[:, :2], axis=1).mean(), 1e-9
        )
        cosine = (p * e).sum(1) / np.maximum(
            np.linalg.norm(p, axis=1) * np.linalg.norm(e, axis=1), 1e-9
        )
        name = f"{low * 100:.0f}-{high * 100:.0f}" if np.isfinite(high) else f">{low * 100:.0f}"
        print(f"{name:<12} {rows.sum():>6}  {ratio:>11.2f}  {np.median(cosine):>6.2f}  "
              f"{horizontal:>22.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
