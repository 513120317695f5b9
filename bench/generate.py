"""Benchmark: images per second of `generate` against a bare render loop, as ratios.

The bare loop renders, in this process, exactly the frames the generator recorded (same scene,
size, camera poses and distractor layouts, in the environment ``make_env(config.task)``) and
does nothing else. Budgets (bench/budgets.py): one worker at least 0.8x the bare render rate,
two workers at least 1.6x one worker. Prints an ``ok`` / ``MISSED`` line per budget and exits 1
when one is missed.

    python bench/generate.py [--demos 150] [--scene scene1] [--distractors scene]
                             [--width 128 --height 96] [--expert-noise 0.4]
                             [--supersample K] [--task disc-insertion]

With ``--expert-noise`` the generator draws and executes the DART noise; the bare loop renders
the same (noisy) camera poses, so the ratio prices the noise's own cost. With ``--task
disc-insertion`` (``--distractors none`` or ``random``) the bare loop poses the arm (untimed)
so that the wrist camera is at each recorded pose, hand and disc in view as they were, so the
ratio prices the arm's physics and IK.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from budgets import GENERATE_ONE_WORKER, GENERATE_TWO_WORKERS, check, exit_code

from lit_attention import keys
from lit_attention.data.cache import open_dataset
from lit_attention.data.config import GenerationConfig, default_distractors
from lit_attention.data.generate import generate_dataset
from lit_attention.sim.task import make_env


def bare_render_rate(config: GenerationConfig, root: Path) -> float:
    """Frames per second of rendering alone, over exactly the camera poses (and distractor
    layouts) of a generated dataset: the floor that generation overhead is measured against."""
    dataset = open_dataset(root, verify=False)
    poses = np.asarray(dataset.arrays[keys.CAMERA_POSE], dtype=np.float64)
    with make_env(config.task) as env:
        elapsed = 0.0
        for spec, demo in zip(dataset.demos, dataset.demo_slices(), strict=True):
            env.reset(spec, render=False)
            for pose in poses[demo]:
                env.place_camera(pose)  # not timed: on the disc task it poses the arm by IK
                start = time.perf_counter()
                env.world.render(env.camera)
                elapsed += time.perf_counter() - start
    return len(poses) / elapsed


def generate_rate(config: GenerationConfig, root: Path, workers: int) -> float:
    start = time.perf_counter()
    generate_dataset(config, root, workers=workers, overwrite=True)
    elapsed = time.perf_counter() - start
    return len(open_dataset(root, verify=False)) / elapsed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="reaching")
    parser.add_argument("--scene", default="scene1")
    parser.add_argument("--distractors", default=None)
    parser.add_argument("--demos", type=int, default=150)
    parser.add_argument("--width", type=int, default=128)
    parser.add_argument("--height", type=int, default=96)
    parser.add_argument("--expert-noise", type=float, default=0.0)
    parser.add_argument("--supersample", type=int, default=1)
    args = parser.parse_args()
    distractors = args.distractors or default_distractors(args.task)
    config = GenerationConfig(
        task_kind=args.task, scene=args.scene, distractors=distractors, demos=args.demos,
        test_trajectories=100,
        width=args.width, height=args.height, expert_noise=args.expert_noise,
        supersample=args.supersample,
    )  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "bench"
        one = generate_rate(config, root, workers=1)
        two = generate_rate(config, root, workers=2)
        bare = bare_render_rate(config, root)
    print(f"bare render loop   : {bare:8.1f} images/s")
    print(f"generate, 1 worker : {one:8.1f} images/s")
    print(f"generate, 2 workers: {two:8.1f} images/s")
    return exit_code(
        [
            check("generate 1 worker / bare render loop", one / bare, GENERATE_ONE_WORKER),
            check("generate 2 workers / 1 worker", two / one, GENERATE_TWO_WORKERS),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
