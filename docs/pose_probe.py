"""What predicts the expert's action: an MLP probe from privileged inputs to the cached labels.

Trains a small MLP (64-64, ReLU, Adam 1e-3, batches of 32) from one input of every frame to
its expert action on the training demonstrations, and reports the validation MSE (summed over
the six components, the validation block's frames, best epoch) beside the score of always
predicting the training mean. With the target fixed on the table the camera pose alone gives
the action; with random target placement it should not, so only finding the target helps:

    python docs/pose_probe.py --data data/scene1 [--inputs camera_pose relative_pose] [--epochs 300]

Inputs: ``camera_pose`` (world frame), ``relative_pose`` (the target in the camera frame),
``target_pixel`` and ``camera_pose+target_pixel``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from torch import nn

from lit_attention import keys
from lit_attention.data.cache import Dataset, open_dataset
from lit_attention.data.splits import TRAIN_BLOCK, split_demos

INPUTS = ("camera_pose", "relative_pose", "target_pixel", "camera_pose+target_pixel")
HIDDEN = 64  # the relative baseline's MLP width (original code section 3)


def frames_of(dataset: Dataset, demos: range) -> np.ndarray:
    slices = dataset.demo_slices()
    return np.concatenate([np.arange(slices[i].start, slices[i].stop) for i in demos])


def probe_input(dataset: Dataset, name: str) -> np.ndarray:
    """The probe's input features of every frame, float32 ``(N, D)``."""
    parts = [np.asarray(dataset.arrays[key], dtype=np.float32) for key in name.split("+")]
    return np.concatenate(parts, axis=1)


def probe(
    features: np.ndarray, actions: np.ndarray, train: np.ndarray, val: np.ndarray, epochs: int
) -> float:
    """Best validation MSE (summed over components) of an MLP trained on ``train`` rows."""
    torch.manual_seed(0)
    mean, std = features[train].mean(0), features[train].std(0) + 1e-6
    x = torch.from_numpy((features - mean) / std)
    y = torch.from_numpy(actions)
    net = nn.Sequential(
        nn.Linear(x.shape[1], HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
        nn.Linear(HIDDEN, y.shape[1]),
    )  # fmt: skip
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    train_rows, best = torch.from_numpy(train), np.inf
    for _ in range(epochs):
        for batch in train_rows[torch.randperm(len(train_rows))].split(32):
            optimiser.zero_grad()
            ((net(x[batch]) - y[batch]) ** 2).sum(1).mean().backward()
            optimiser.step()
        with torch.no_grad():
            best = min(best, float(((net(x[val]) - y[val]) ** 2).sum(1).mean()))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--inputs", nargs="+", default=list(INPUTS), choices=INPUTS)
    parser.add_argument("--epochs", type=int, default=300)
    parser.add_argument("--json", action="store_true", help="print the scores as JSON")
    args = parser.parse_args()
    dataset = open_dataset(args.data)
    train_demos, val_demos, _ = split_demos(dataset.base_demos, TRAIN_BLOCK)  # DAgger's left out
    train, val = frames_of(dataset, train_demos), frames_of(dataset, val_demos)
    actions = np.array(dataset.arrays[keys.ACTION], dtype=np.float32)  # writable, for torch
    scores = {"mean action": float(((actions[val] - actions[train].mean(0)) ** 2).sum(1).mean())}
    for name in args.inputs:
        scores[name] = probe(probe_input(dataset, name), actions, train, val, args.epochs)
        print(f"{name:<26} val MSE {scores[name]:.4f}", flush=True)
    print(f"{'mean action':<26} val MSE {scores['mean action']:.4f}")
    if args.json:
        print(json.dumps({"data": args.data, "epochs": args.epochs, "val_mse": scores}))


if __name__ == "__main__":
    main()
