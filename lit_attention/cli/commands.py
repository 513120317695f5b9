"""What each ``lit-attention`` subcommand runs, from its parsed arguments: thin calls into the
library, and the one-line reports of user errors every command shares."""

from __future__ import annotations

import argparse
from pathlib import Path

from lit_attention.common.errors import ExperimentError, UsageError, config_error_line
from lit_attention.data.cache import open_dataset
from lit_attention.data.config import GenerationConfig, default_demos, default_distractors
from lit_attention.data.generate import generate_dataset
from lit_attention.data.splits import minimum_demos
from lit_attention.eval.episodes import TEST_DISTRACTORS
from lit_attention.eval.rollout import RolloutError


def seed_value(text: str) -> int:
    """A seed: a whole number of at least 0 (numpy's generators take no other)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"seed {text!r} must be a whole number >= 0")
    return value


def generate(args: argparse.Namespace) -> int:
    from lit_attention.eval.progress import demo_bar

    config = GenerationConfig(
        task_kind=args.task,
        scene=args.scene,
        distractors=args.distractors or default_distractors(args.task),
        demos=default_demos(args.task) if args.demos is None else args.demos,
        test_trajectories=args.test_trajectories,
        seed=args.seed,
        test_seed=args.test_seed,
        width=args.width,
        height=args.height,
        supersample=args.supersample,
        expert_noise=args.expert_noise,
        target_placement=args.target_placement,
        textures=args.textures,
    )
    config.validate()  # before the bar: a bad value ends in one line
    if config.demos < minimum_demos():  # what fit needs, refused before anything is made
        raise UsageError(
            f"--demos {config.demos} is too few to train on: a dataset is split 80/10/10 by "
            f"demonstrations, so at least {minimum_demos()} are needed"
        )
    desc = f"generate {config.task.scene}"
    with demo_bar(desc, config.demos, disable=args.quiet) as progress:
        root = generate_dataset(
            config, args.out, args.workers, args.overwrite, args.resume, progress=progress
        )
    dataset = open_dataset(root, verify=False)
    print(f"wrote {len(dataset)} samples from {dataset.num_demos} demos to {root}")
    return 0


def robustness(args: argparse.Namespace) -> int:
    from lit_attention.common.checkpoints import check_checkpoint_file

    for ckpt in args.ckpt:
        check_checkpoint_file(ckpt, "--ckpt")
    if args.trajectories < 1:
        raise UsageError(f"--trajectories must be at least 1, got {args.trajectories}")
    if args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    from lit_attention.runs.robustness import run_robustness

    run_robustness(
        args.ckpt, args.out, factors=args.factors, strengths=args.strengths,
        trajectories=args.trajectories, workers=args.workers, data=args.data, seed=args.seed,
        quiet=args.quiet,
    )  # fmt: skip
    return 0


def inspect(args: argparse.Namespace) -> int:
    import json

    from lit_attention.data.inspect import format_summary, preview_montage, summarise
    from lit_attention.data.writing import write_png

    if args.preview and args.preview_demos < 1:
        raise UsageError(f"--preview-demos must be at least 1, got {args.preview_demos}")
    dataset = open_dataset(args.root, verify=not args.no_verify)
    summary = summarise(dataset)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    if args.preview:
        write_png(args.preview, preview_montage(dataset, demos=args.preview_demos))
        print(f"preview written to {args.preview}")
    return 0


def evaluate(args: argparse.Namespace) -> int:
    from lit_attention.common.checkpoints import check_checkpoint_file
    from lit_attention.data.writing import check_writable

    check_checkpoint_file(args.ckpt, "--ckpt")  # the cheap refusals before the training stack
    if args.data is not None:
        open_dataset(args.data, verify=False)
    check_writable(args.out, "--out")
    from lit_attention.eval.progress import episode_bar
    from lit_attention.report.summaries import grounding_line, test_line
    from lit_attention.runs.evaluation import evaluate_checkpoint

    summary = evaluate_checkpoint(
        args.ckpt, data=args.data, trajectories=args.trajectories,
        test_distractors=args.test_distractors, test_seed=args.test_seed,
        workers=args.workers, steps=args.steps, out=args.out,
        progress=episode_bar("evaluate", disable=args.quiet), films=args.films,
        grounding=not args.no_grounding,
    )  # fmt: skip
    print(test_line(summary, wrote=args.out))
    if summary["grounding"]:
        print(grounding_line(summary["grounding"]))
    if args.films:
        stem = Path(args.out).with_suffix("")
        count = min(args.films, summary["episodes_count"])  # one per episode at most
        films = [f"{stem}_film_{i:02d}{ext}" for i in range(count) for ext in (".gif", ".png")]
        print(f"wrote {count} films: {', '.join(films)}")
    bands = summary["success_by_start_yaw"]
    phases = summary["failures_by_phase"]  # None where the rule is not a distance
    print(
        "by |start yaw| (rad): " + ", ".join(
            f"{band} {stats['success_rate'] or 0:.2f} ({stats['episodes']})"
            for band, stats in bands.items()
        ) + ("" if phases is None else f"; failures: far {phases['far']}, slow-down "
             f"{phases['slow_down']}, hover {phases['hover']}")
    )  # fmt: skip
    if summary.get("failures_by_reason"):  # the environment's own reasons (disc insertion)
        reasons = summary["failures_by_reason"].items()
        print("failures by reason: " + ", ".join(f"{r} {n}" for r, n in reasons))
    return 0


def reproduce(args: argparse.Namespace) -> int:
    from lit_attention.runs.grid import HEARTBEAT_SECONDS, run_grid

    if bool(args.plan) == bool(args.config):
        raise UsageError("reproduce takes --plan PLAN or --config FILE ... (one of them)")
    plan_only = [("--only", args.only), ("--jobs", args.jobs != 1), ("--dry-run", args.dry_run)]
    for flag, given in plan_only:
        if given and not args.plan:
            raise UsageError(f"{flag} selects cells of a plan; pass --plan PLAN")
    if args.plan:
        return _reproduce_plan(args)

    for setting in args.test_distractors:
        if setting not in TEST_DISTRACTORS:
            raise UsageError(
                f"unknown test distractors {setting!r}; choose one of {', '.join(TEST_DISTRACTORS)}"
            )
    for flag, given in (("--worker", args.worker), ("--heartbeat", args.heartbeat is not None)):
        if given and not args.storage:
            raise UsageError(f"{flag} shares a grid through --storage URL; pass one")
    heartbeat = HEARTBEAT_SECONDS if args.heartbeat is None else args.heartbeat
    if heartbeat < 1:
        raise UsageError(f"--heartbeat must be at least 1 second, got {heartbeat}")
    run_grid(
        args.config, args.seeds, args.out or "results/scene1", overrides=args.override or [None],
        settings=["dataset", *[s for s in args.test_distractors if s != "dataset"]],
        extra=args.extra, storage=args.storage, worker_only=args.worker, heartbeat=heartbeat,
    )  # fmt: skip
    return 0


def _reproduce_plan(args: argparse.Namespace) -> int:
    from lit_attention.runs.plan_run import DOCS_RECORDS, PROJECT_ROOT, run_plan

    grid_only = [("--override", args.override), ("--heartbeat", args.heartbeat is not None),
                 ("extra fit arguments", args.extra)]  # fmt: skip
    for flag, given in grid_only:
        if given:
            raise UsageError(f"{flag} is for a grid of --config files; a plan names its own")
    records = Path(args.records)
    published = records.resolve() == DOCS_RECORDS.resolve()  # its README shows the headline
    run_plan(
        args.plan, args.out or "results/plan", only=args.only or (), jobs=args.jobs,
        storage=args.storage, worker=args.worker, dry_run=args.dry_run, records_file=records,
        docs=records.parent / "results", readme=PROJECT_ROOT / "README.md" if published else None,
    )  # fmt: skip
    return 0


def report(args: argparse.Namespace) -> int:
    from lit_attention.report.tables import write_report

    data_root = Path(args.data_root) if args.data_root else None
    readme = Path(args.readme) if args.readme else None
    write_report(
        [Path(p) for p in args.results], Path(args.out), args.tables, data_root, readme=readme
    )
    return 0


def dagger(args: argparse.Namespace) -> int:
    from lit_attention.runs.dagger import DaggerConfig, run_dagger

    config = DaggerConfig(
        configs=tuple(args.config), rounds=args.rounds, episodes=args.episodes, beta=args.beta,
        warm_start=args.warm_start, seed=args.seed, val_episodes=args.val_episodes,
        fit_args=tuple(args.extra),
    )  # fmt: skip
    config.validate()  # before any fit is built: bad input fails at once
    if args.workers < 1:  # else only the first validation episodes, after round 0, refuse it
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    try:
        run_dagger(config, args.out, workers=args.workers)
    except lightning_errors() as error:
        raise UsageError(config_error_line(error)) from None
    return 0


def sweep(args: argparse.Namespace) -> int:
    from lit_attention.runs.sweeps import run_sweep

    try:
        run_sweep(
            args.kind, args.config, args.out, trials=args.trials, storage=args.storage,
            study_name=args.study, workers=1 if args.worker else args.workers,
            fit_args=args.extra, keypoints=args.keypoints, seed=args.seed,
            evaluate=not args.no_evaluate, worker_only=args.worker,
        )  # fmt: skip
    except lightning_errors() as error:
        raise UsageError(config_error_line(error)) from None
    return 0


def rl_crop(args: argparse.Namespace) -> int:
    from lit_attention.data.cache import open_dataset
    from lit_attention.data.splits import rl_splits
    from lit_attention.rl.agent import dsae_features, train_crop_agent

    if args.observation not in ("image", "keypoints"):
        raise UsageError(f"unknown observation {args.observation!r}; choose image or keypoints")
    if args.observation == "keypoints" and args.dsae_checkpoint is None:
        raise UsageError("--observation keypoints needs --dsae-checkpoint, the DSAE to observe")
    if args.observation == "image" and args.dsae_checkpoint is not None:
        raise UsageError("--observation image takes no --dsae-checkpoint (the agent sees pixels)")
    if (Path(args.out) / "agent.zip").exists():
        raise UsageError(f"{args.out} already holds an agent (agent.zip); pass another --out")
    train, val = rl_splits(open_dataset(args.data).base_demos)  # DAgger's added demos unused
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


def fit_interrupted(stop: BaseException) -> str:
    """What to do after Ctrl-C stopped a fit: resume its dataset's generation, or the fit."""
    from lit_attention.data.generate import GenerationInterrupted

    cause = stop if isinstance(stop, GenerationInterrupted) else stop.__context__
    if isinstance(cause, GenerationInterrupted):
        return str(cause)
    return ("interrupted; a fit that saved an epoch continues with --ckpt_path "
            "RUN/checkpoints/last.ckpt (RUN: its run folder)")  # fmt: skip


def user_errors() -> tuple[type[BaseException], ...]:
    """What every command reports as one ``error:`` line (exit 2) instead of a traceback:
    bad input (``ValueError``, which covers bad datasets and checkpoints), the file system
    (``OSError``: a full disk, an unwritable directory), failed rollouts and failed runs of
    a grid."""
    return UsageError, ValueError, OSError, RolloutError, ExperimentError


def lightning_errors() -> tuple[type[BaseException], ...]:
    """:func:`user_errors`, and those of a fit run in the command's process (``dagger``,
    ``sweep``): a bad config, and a loss or weight that became NaN or infinite."""
    from jsonargparse import ArgumentError
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    from callbacks.guard import NonFiniteError

    return (*user_errors(), ArgumentError, MisconfigurationException, NonFiniteError)
