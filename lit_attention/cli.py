"""The ``lit-attention`` command: the argparse front end, holding no library logic.

Subcommands: ``generate`` and ``inspect`` (datasets), ``fit``, ``validate`` and ``test``
(handed to the LightningCLI of :mod:`lit_attention.training`, also reachable as ``lightning
fit ...``), ``evaluate`` (closed-loop evaluation of a checkpoint), ``reproduce`` (configs x
seeds, tabulated), ``dagger`` (DAgger rounds), ``sweep`` and ``rl-crop``. Bad input ends with a
one-line ``error: ...`` on stderr and a non-zero exit status, leaving whatever is on disk
untouched.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lit_attention.config_errors import LIGHTNING_COMMANDS, UsageError
from lit_attention.data.cache import open_dataset
from lit_attention.data.generate import GENERATION_DEFAULTS, GenerationConfig, generate_dataset
from lit_attention.eval.episodes import TEST_DISTRACTORS
from lit_attention.eval.relabel import DAGGER_SEED, VALIDATION_EPISODES
from lit_attention.eval.rollout import RolloutError
from lit_attention.sim.expert import MAX_NOISE
from lit_attention.sim.scenes import DISTRACTOR_MODES, SCENES


def _generate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    config = GenerationConfig(
        scene=args.scene,
        distractors=args.distractors,
        demos=args.demos,
        test_trajectories=args.test_trajectories,
        seed=args.seed,
        test_seed=args.test_seed,
        width=args.width,
        height=args.height,
        supersample=args.supersample,
        expert_noise=args.expert_noise,
    )
    bar = tqdm(total=args.demos, unit="demo", desc=f"generate {args.scene}", disable=args.quiet)

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    try:
        root = generate_dataset(
            config, args.out, args.workers, args.overwrite, args.resume, progress=progress
        )
    finally:
        bar.close()
    dataset = open_dataset(root, verify=False)
    print(f"wrote {len(dataset)} samples from {dataset.num_demos} demos to {root}")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    import json

    from lit_attention.data.inspect import format_summary, preview_montage, summarise
    from lit_attention.data.writing import write_png

    dataset = open_dataset(args.root, verify=not args.no_verify)
    summary = summarise(dataset)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    if args.preview:
        write_png(args.preview, preview_montage(dataset, demos=args.preview_demos))
        print(f"preview written to {args.preview}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from lit_attention.evaluation import evaluate_checkpoint

    bar = tqdm(total=args.trajectories, unit="episode", desc="evaluate", disable=args.quiet)
    try:
        summary = evaluate_checkpoint(
            args.ckpt, data=args.data, trajectories=args.trajectories,
            test_distractors=args.test_distractors, test_seed=args.test_seed,
            workers=args.workers, steps=args.steps, out=args.out, progress=bar.update,
            films=args.films,
        )  # fmt: skip
    finally:
        bar.close()
    print(
        f"success rate {summary['success_rate']:.3f} over {summary['episodes_count']} episodes, "
        f"mean final distance {summary['mean_final_distance'] * 100:.2f} cm; wrote {args.out}"
    )
    if args.films:
        stem = Path(args.out).with_suffix("")
        print(f"wrote {args.films} films: {stem}_film_NN.gif and .png (NN from 00)")
    bands = summary["success_by_start_yaw"]
    phases = summary["failures_by_phase"]
    print(
        "by |start yaw| (rad): " + ", ".join(
            f"{band} {stats['success_rate'] or 0:.2f} ({stats['episodes']})"
            for band, stats in bands.items()
        ) + f"; failures: far {phases['far']}, slow-down {phases['slow_down']}, "
        f"hover {phases['hover']}"
    )  # fmt: skip
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from lit_attention.grid import run_grid

    for setting in args.test_distractors:
        if setting not in TEST_DISTRACTORS:
            raise UsageError(
                f"unknown test distractors {setting!r}; choose one of {', '.join(TEST_DISTRACTORS)}"
            )
    run_grid(
        args.config, args.seeds, args.out, overrides=args.override or [None],
        settings=["dataset", *[s for s in args.test_distractors if s != "dataset"]],
        extra=args.extra,
    )  # fmt: skip
    return 0


def _dagger(args: argparse.Namespace) -> int:
    from lit_attention.dagger import DaggerConfig, run_dagger

    config = DaggerConfig(
        configs=tuple(args.config), rounds=args.rounds, episodes=args.episodes, beta=args.beta,
        warm_start=args.warm_start, seed=args.seed, val_episodes=args.val_episodes,
        fit_args=tuple(args.extra),
    )  # fmt: skip
    config.validate()  # before Lightning is imported: bad input fails at once
    try:
        run_dagger(config, args.out, workers=args.workers)
    except _lightning_errors() as error:
        raise UsageError(config_error_line(error)) from None
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from lit_attention.sweeps import run_sweep

    try:
        run_sweep(
            args.kind, args.config, args.out, trials=args.trials, storage=args.storage,
            study_name=args.study, workers=1 if args.worker else args.workers,
            fit_args=args.extra, keypoints=args.keypoints, seed=args.seed,
            evaluate=not args.no_evaluate, worker_only=args.worker,
        )  # fmt: skip
    except _lightning_errors() as error:
        raise UsageError(config_error_line(error)) from None
    return 0


def _rl_crop(args: argparse.Namespace) -> int:
    from lit_attention.data.cache import open_dataset
    from lit_attention.data.splits import split_demos
    from lit_attention.rl.agent import dsae_features, train_crop_agent

    if args.observation not in ("image", "keypoints"):
        raise UsageError(f"unknown observation {args.observation!r}; choose image or keypoints")
    if (args.observation == "keypoints") != (args.dsae_checkpoint is not None):
        raise UsageError("--observation keypoints needs --dsae-checkpoint, and only it does")
    train, val, _ = split_demos(len(open_dataset(args.data).demo_slices()), 0.8)
    features = None if args.dsae_checkpoint is None else dsae_features(args.dsae_checkpoint)
    summary = train_crop_agent(
        args.data, (train, val), args.algo, args.timesteps, args.out, features=features,
        inner_epochs=args.inner_epochs, every=args.every, seed=args.seed,
        buffer_size=args.buffer_size,
    )  # fmt: skip
    print(
        f"{args.algo}: validation crop-to-target distance {summary['val_pixel_distance']:.1f} px "
        f"(the image centre: {summary['centre_pixel_distance']:.1f} px); wrote {args.out}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lit-attention", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    gen = commands.add_parser("generate", help="record expert demonstrations into a dataset")
    d = GENERATION_DEFAULTS
    gen.add_argument("--scene", default=d.scene, help=f"one of {', '.join(SCENES)}")
    gen.add_argument(
        "--distractors", default=d.distractors, help=f"one of {', '.join(DISTRACTOR_MODES)}"
    )
    gen.add_argument("--demos", type=int, default=d.demos, help="number of demonstrations")
    gen.add_argument(
        "--test-trajectories", type=int, default=d.test_trajectories, help="held-out test episodes"
    )
    gen.add_argument("--seed", type=int, default=d.seed, help="seed of the demonstrations")
    gen.add_argument("--test-seed", type=int, default=d.test_seed, help="seed of the tests")
    gen.add_argument("--width", type=int, default=d.width, help="image width in pixels")
    gen.add_argument("--height", type=int, default=d.height, help="image height in pixels")
    gen.add_argument(
        "--supersample", type=int, default=d.supersample,
        help="render k times larger, then area-resize",
    )  # fmt: skip
    gen.add_argument(
        "--expert-noise", type=float, default=d.expert_noise, metavar="ALPHA",
        help="DART drift correction: the camera executes the expert's label plus Gaussian noise "
        "of std ALPHA x the label's norm (velocity and rotation separately), while the recorded "
        "label stays the clean expert label at the state visited; 0 (default) is the thesis's "
        f"clean demonstrations, at most {MAX_NOISE:g}",
    )  # fmt: skip
    gen.add_argument("--workers", type=int, default=1, help="worker processes")
    gen.add_argument("--out", required=True, help="dataset directory to create")
    mode = gen.add_mutually_exclusive_group()
    mode.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    mode.add_argument("--resume", action="store_true", help="continue an interrupted generation")
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    gen.set_defaults(func=_generate)

    ins = commands.add_parser("inspect", help="print statistics and write a preview montage")
    ins.add_argument("root", help="dataset directory")
    ins.add_argument("--preview", help="write a PNG montage of first frames here")
    ins.add_argument("--preview-demos", type=int, default=8, help="demos in the montage")
    ins.add_argument("--json", action="store_true", help="print the summary as JSON")
    ins.add_argument("--no-verify", action="store_true", help="skip checksum verification")
    ins.set_defaults(func=_inspect)

    ev = commands.add_parser("evaluate", help="closed-loop evaluation of a checkpoint")
    ev.add_argument("--ckpt", required=True, help="checkpoint written by `fit`")
    ev.add_argument("--data", help="dataset directory (default: the one the model trained on)")
    ev.add_argument("--trajectories", type=int, help="number of test trajectories (default: all)")
    ev.add_argument("--test-distractors", default="dataset", help=", ".join(TEST_DISTRACTORS))
    ev.add_argument(
        "--test-seed", type=int,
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
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=_evaluate)

    rep = commands.add_parser(
        "reproduce", help="train configs over several seeds and tabulate mean +/- std"
    )
    rep.add_argument("--config", action="append", required=True, help="a config (repeatable)")
    rep.add_argument(
        "--override", action="append",
        help="an override config applied after each config, one grid row each (repeatable)",
    )  # fmt: skip
    rep.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    rep.add_argument(
        "--test-distractors", nargs="+", default=["dataset"],
        help=f"evaluate every best checkpoint under each of {', '.join(TEST_DISTRACTORS)}",
    )  # fmt: skip
    rep.add_argument("--out", default="results/scene1", help="runs and results.md go here")
    rep.add_argument("extra", nargs="*", help="more `fit` arguments, after `--`")
    rep.set_defaults(func=_reproduce)

    dg = commands.add_parser(
        "dagger", help="DAgger: retrain on the policy's own rollouts, relabelled by the expert"
    )
    dg.add_argument("--config", action="append", required=True, help="a config (repeatable)")
    dg.add_argument(
        "--rounds", type=int, required=True, help="rounds of rollouts and retraining after round 0"
    )
    dg.add_argument(
        "--episodes", type=int, required=True, help="rollouts (new demonstrations) per round"
    )
    dg.add_argument(
        "--beta", type=float, default=0.0,
        help="round r executes the expert's action instead of the policy's with probability "
        "BETA**r at each step (default 0: the policy alone)",
    )  # fmt: skip
    dg.add_argument(
        "--warm-start", action="store_true",
        help="start each round from the previous round's weights (default: from scratch)",
    )  # fmt: skip
    dg.add_argument(
        "--seed", type=int, default=DAGGER_SEED,
        help="seed of the rollouts' start offsets (not the dataset's seeds nor the validation "
        "episodes' 7; default %(default)s)",
    )  # fmt: skip
    dg.add_argument(
        "--val-episodes",
        type=int,
        default=VALIDATION_EPISODES,
        help="validation episodes after each round (default %(default)s)",
    )
    dg.add_argument(
        "--workers", type=int, default=2, help="rollout processes for evaluations (default 2)"
    )
    dg.add_argument("--out", required=True, help="rounds, dataset versions and results go here")
    dg.add_argument("extra", nargs="*", help="more `fit` arguments, after `--`")
    dg.set_defaults(func=_dagger)

    sw = commands.add_parser(
        "sweep", help="Optuna sweep of a crop network's window size or of its DSAE keypoint"
    )
    sw.add_argument("kind", help="what the trials vary: window-size or feature-index")
    sw.add_argument("--config", required=True, help="the model config each trial trains")
    sw.add_argument("--out", required=True, help="trials, study, results and plots go here")
    sw.add_argument("--trials", type=int, help="trials in all (default: 64, or one per keypoint)")
    sw.add_argument(
        "--storage", help="an Optuna RDB URL shared by workers on several machines "
        "(default: a journal file in --out)",
    )  # fmt: skip
    sw.add_argument("--study", help="study name (default: the sweep and config names)")
    sw.add_argument("--workers", type=int, default=1, help="local worker processes")
    sw.add_argument(
        "--keypoints", type=int, default=64, help="the DSAE's keypoints (feature-index)"
    )
    sw.add_argument("--seed", type=int, default=0, help="sampler seed")
    sw.add_argument("--no-evaluate", action="store_true", help="skip the best trial's rollouts")
    sw.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    sw.set_defaults(func=_sweep, extra=[])  # `fit` arguments after `--` (see main)

    rl = commands.add_parser("rl-crop", help="train the RL cropping agent (SAC or PPO)")
    rl.add_argument(
        "--algo", required=True, choices=("sac", "ppo"), help="stable-baselines3 algorithm"
    )
    rl.add_argument("--data", default="data/scene1", help="dataset directory")
    rl.add_argument("--out", required=True, help="agent, TensorBoard logs and result.json go here")
    rl.add_argument("--timesteps", type=int, default=100_000, help="environment steps")
    rl.add_argument("--observation", default="keypoints", help="image or keypoints (a DSAE's)")
    rl.add_argument("--dsae-checkpoint", help="the DSAE whose keypoints the agent observes")
    rl.add_argument("--inner-epochs", type=int, default=3, help="CoordConv epochs per reward")
    rl.add_argument("--every", type=int, default=25_000, help="steps between validation walks")
    rl.add_argument("--seed", type=int, default=0, help="agent and inner-network seed")
    rl.add_argument("--buffer-size", type=int, help="SAC replay buffer (default: 1e6)")
    rl.set_defaults(func=_rl_crop)

    for name in LIGHTNING_COMMANDS:
        commands.add_parser(name, help=f"LightningCLI {name} (see `lit-attention {name} --help`)")
    return parser


def lightning_main() -> None:
    """Entry point of the ``lightning`` console script: ``lightning fit --config X.yaml``."""
    argv = sys.argv[1:]
    if argv and argv[0] not in (*LIGHTNING_COMMANDS, "-h", "--help", "--version"):
        sys.exit(
            f"error: unknown subcommand {argv[0]!r}; choose one of {', '.join(LIGHTNING_COMMANDS)}"
        )
    sys.exit(_run_lightning(None))


def one_line(error: BaseException) -> str:
    """The line of an error message that names the problem.

    jsonargparse wraps a constructor's ``ValueError`` in a report over every type of a Union
    ("Does not validate against any of the Union subtypes ... - <ours> - Expected NoneType");
    the constructor's own message is the useful one.
    """
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    causes = [line[2:] for line in lines if line.startswith("- ") and "NoneType" not in line]
    return causes[0] if causes else (lines[0] if lines else type(error).__name__)


def user_errors() -> tuple[type[BaseException], ...]:
    """What every command reports as one ``error:`` line (exit 2) instead of a traceback:
    bad input (``ValueError``, which covers bad datasets and checkpoints), the file system
    (``OSError``: a full disk, an unwritable directory), and failed rollouts."""
    return UsageError, ValueError, OSError, RolloutError


def _lightning_errors() -> tuple[type[BaseException], ...]:
    from jsonargparse import ArgumentError
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    return (*user_errors(), ArgumentError, MisconfigurationException)


def _run_lightning(args: Sequence[str] | None) -> int:
    errors = _lightning_errors()
    try:
        from lit_attention.training import cli_main

        cli_main(None if args is None else list(args))
    except errors as error:
        print(f"error: {config_error_line(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted; continue with --ckpt_path RUN/checkpoints/last.ckpt",
              file=sys.stderr)  # fmt: skip
        return 130
    return 0


def config_error_line(error: BaseException) -> str:
    """One line for a LightningCLI error; an unknown key gets the nearest valid one."""
    from lit_attention.config_errors import explain

    return explain(error) or one_line(error)


def main(argv: Sequence[str] | None = None) -> int:
    from_command_line = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in LIGHTNING_COMMANDS:
        # Let LightningCLI read sys.argv itself when it is ours: DDP relaunches the same argv.
        return _run_lightning(None if from_command_line else argv)
    parser = build_parser()
    extra: list[str] = []
    if argv and argv[0] == "sweep" and "--" in argv:  # after the kind, argparse cannot split
        split = argv.index("--")
        argv, extra = argv[:split], argv[split + 1 :]
    args = parser.parse_args(argv)
    if extra:
        args.extra = extra
    try:
        return args.func(args)
    except user_errors() as error:
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        again = "--resume" if args.command == "generate" else "the same command"
        print(f"error: interrupted; rerun with {again} to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
