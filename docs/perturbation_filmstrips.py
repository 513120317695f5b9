"""What each perturbation factor does to a frame: one PNG grid per factor, for docs/robustness.md.

For every factor Scene 1 offers, this resets one fixed test-like episode (the task's own
``sample_episode`` on a fixed seed) unperturbed and at strengths 1, 2 and 3, and writes
``docs/figures/perturbations/FACTOR.png``: columns unperturbed, 1, 2, 3; the top row is the
episode's first frame, the bottom row the frame after the expert's first
:data:`EXPERT_STEPS` steps (the same camera path in every column: no factor moves the robot).
No policy is involved:

    python docs/perturbation_filmstrips.py [--out docs/figures/perturbations]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from lit_attention import keys
from lit_attention.sim.layout import episode_rng
from lit_attention.sim.perturb import STRENGTHS, factors_for, perturbation
from lit_attention.sim.task import REACHING, Task, make_env

EPISODE_SEED = 7  # the fixed episode: episode 0 of this seed, the scene's own distractors
EXPERT_STEPS = 18  # the second row: about 35 cm above the target, its texture readable
UPSCALE = 1  # the stored 128x96 frames as they are (a larger scale only repeats pixels)
LABEL_HEIGHT = 14  # pixels of the caption strip above each column
OUT = Path(__file__).resolve().parent / "figures" / "perturbations"


def frames(task: Task, factor: str | None, strength: int = 1) -> list[np.ndarray]:
    """The fixed episode's first frame and the frame after :data:`EXPERT_STEPS` expert steps."""
    spec = task.sample_episode("scene", episode_rng(EPISODE_SEED, 0))
    chosen = None if factor is None else perturbation(factor, strength, task.kind)
    expert = task.expert()
    with make_env(task, chosen) as env:
        obs = env.reset(spec)
        shown = [obs[keys.IMAGE]]
        for _ in range(EXPERT_STEPS):
            obs, _ = env.step(expert.act(obs))
        shown.append(obs[keys.IMAGE])
    return shown


def column(images: list[np.ndarray], caption: str) -> np.ndarray:
    """The images stacked, upscaled, under a caption."""
    big = [
        cv2.resize(i, None, fx=UPSCALE, fy=UPSCALE, interpolation=cv2.INTER_NEAREST) for i in images
    ]
    width = big[0].shape[1]
    label = np.full((LABEL_HEIGHT, width, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(label, caption, (3, LABEL_HEIGHT - 4), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([label, *big], axis=0)


def filmstrip(task: Task, factor: str) -> np.ndarray:
    """The grid of ``factor``: unperturbed, then strengths 1-3, separated by white lines."""
    columns = [column(frames(task, None), "unperturbed")]
    columns += [column(frames(task, factor, s), f"{factor} {s}") for s in STRENGTHS]
    gap = np.full((columns[0].shape[0], 2, 3), 255, np.uint8)
    parts = [part for c in columns for part in (c, gap)][:-1]
    return np.concatenate(parts, axis=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    task = Task()  # Scene 1, 128x96
    for factor in factors_for(REACHING):
        path = args.out / f"{factor}.png"
        cv2.imwrite(
            str(path), filmstrip(task, factor)[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9]
        )
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
