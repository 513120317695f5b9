"""The ``lit-attention`` command: the one place where the packages are wired together.

Subcommands: ``generate`` and ``inspect`` (datasets), ``fit``, ``validate`` and ``test``
(LightningCLI, also reachable as ``lightning fit ...``), ``evaluate`` (closed-loop
evaluation of a checkpoint) and ``reproduce`` (configs x seeds, tabulated). Bad input ends
with a one-line ``error: ...`` on stderr and a non-zero exit status, leaving whatever is on
disk untouched.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.data.generate import DEFAULT_TEST_SEED, GenerationConfig, generate_dataset
from lit_attention.sim.env import EPISODE_STEPS
from lit_attention.sim.scenes import DISTRACTOR_MODES, SCENES

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")


class UsageError(Exception):
    """A user-facing error reported as one line."""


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

    from lit_attention.data.inspect import format_summary, preview_montage, summarise, write_png

    dataset = open_dataset(args.root, verify=not args.no_verify)
    summary = summarise(dataset)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    if args.preview:
        write_png(args.preview, preview_montage(dataset, demos=args.preview_demos))
        print(f"preview written to {args.preview}")
    return 0


# --- training (LightningCLI) -------------------------------------------------------------
def _cli_class():
    """The LightningCLI subclass (built lazily: importing Lightning costs seconds)."""
    from lightning.pytorch.cli import LightningCLI

    from callbacks.rollout import RolloutEvaluation

    class LitAttentionCLI(LightningCLI):
        """Saves the resolved config with each run and, after ``fit``, evaluates the best
        checkpoint closed-loop on all the dataset's test trajectories when a
        ``RolloutEvaluation`` callback is configured (writing ``result.json``)."""

        def before_instantiate_classes(self) -> None:
            # The precision policy (lit_attention.precision): bf16 mixed precision on a CPU
            # with native bf16 unless --trainer.precision says otherwise; stated once.
            from lightning.pytorch.utilities import rank_zero_info

            from lit_attention.policy import import_class
            from lit_attention.precision import default_precision

            config = self.config[self.subcommand] if self.subcommand else self.config
            trainer = config.trainer
            if trainer.precision is None:
                model = import_class(config.model.class_path)
                trainer.precision, reason = default_precision(trainer.accelerator, model)
            else:
                reason = "as set by --trainer.precision or the config"
            rank_zero_info(f"precision {trainer.precision}: {reason}")

        def _parse_ckpt_path(self) -> None:
            # LightningCLI silently swaps the configured model for the checkpoint's; a
            # checkpoint of another family is a mistake worth an error instead.
            from lit_attention.models.base import family_mismatch, stored_policy_class

            subcommand = self.config.get("subcommand")
            ckpt = self.config[subcommand].get("ckpt_path") if subcommand else None
            if ckpt and Path(ckpt).is_file():
                wanted = self.config[subcommand].model.class_path
                stored = stored_policy_class(ckpt)
                if stored and stored != wanted:
                    raise ValueError(family_mismatch(stored, wanted))
            super()._parse_ckpt_path()

        def after_fit(self) -> None:
            rollout = next(
                (c for c in self.trainer.callbacks if isinstance(c, RolloutEvaluation)), None
            )
            log_dir = self.trainer.log_dir  # a collective call under DDP: every rank asks
            if rollout is None or not self.trainer.is_global_zero:
                return
            best = getattr(self.trainer.checkpoint_callback, "best_model_path", "")
            if not best:
                return
            out = Path(log_dir or ".") / "result.json"
            summary = evaluate_checkpoint(
                best, data=str(self.datamodule.root), trajectories=None,
                test_distractors=rollout.test_distractors, workers=rollout.workers,
                steps=rollout.steps, out=str(out), progress=False,
            )  # fmt: skip
            print(
                f"final success rate {summary['success_rate']:.3f} "
                f"({summary['episodes_count']} episodes, best checkpoint {best}); "
                f"mean final distance {summary['mean_final_distance'] * 100:.2f} cm; "
                f"wrote {out}"
            )

    return LitAttentionCLI


def cli_main(args: list[str] | None = None, run: bool = True):
    """Run the LightningCLI (``args`` includes the subcommand; ``None`` reads ``sys.argv``)."""
    from datamodules.demonstrations import DemonstrationDataModule
    from lit_attention.models.base import BasePolicy

    return _cli_class()(
        BasePolicy,
        DemonstrationDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        seed_everything_default=0,
        save_config_kwargs={"overwrite": True},
        args=args,
        run=run,
    )


def load_policy(ckpt: str):
    """Load any policy checkpoint (its class is recorded in it) onto the CPU, in eval mode."""
    from lit_attention.models.base import BasePolicy

    if not Path(ckpt).is_file():
        raise UsageError(f"checkpoint {ckpt} does not exist")
    try:
        policy = BasePolicy.load_policy(ckpt)
    except (RuntimeError, EOFError, OSError) as error:
        raise UsageError(f"{ckpt} is not a readable checkpoint ({error})") from None
    return policy.eval()


def evaluate_checkpoint(
    ckpt: str,
    data: str | None = None,
    trajectories: int | None = None,
    test_distractors: str = "dataset",
    test_seed: int | None = None,
    workers: int = 1,
    steps: int = EPISODE_STEPS,
    out: str = "result.json",
    progress: bool = True,
) -> dict:
    """Closed-loop evaluation of a checkpoint; writes and returns the ``result.json`` payload."""
    import torch
    from tqdm import tqdm

    from datamodules.demonstrations import DemonstrationDataModule
    from lit_attention.data.cache import atomic_write_json
    from lit_attention.eval.metrics import summarise
    from lit_attention.eval.rollout import (
        RolloutRunner,
        RolloutTask,
        check_render_settings,
        test_episodes,
    )

    policy = load_policy(ckpt)
    checkpoint = torch.load(ckpt, map_location="cpu", weights_only=False)
    root = data or checkpoint.get("datamodule_hyper_parameters", {}).get("root")
    if root is None:
        raise UsageError(f"{ckpt} does not name its dataset; pass --data DIR")
    dataset = open_dataset(root)
    # Lightning files a datamodule's state_dict under its class name.
    datamodule_state = checkpoint.get(DemonstrationDataModule.__qualname__, {})
    trained_on = datamodule_state.get("render_settings")
    check_render_settings(trained_on, dataset)
    episodes = test_episodes(dataset, trajectories, test_distractors, test_seed)
    bar = tqdm(total=len(episodes), unit="episode", desc="evaluate", disable=not progress)
    with RolloutRunner(RolloutTask.from_dataset(dataset, steps), workers) as runner:
        results = runner.run(policy, episodes, progress=bar.update)
    bar.close()
    summary = summarise(results)
    summary.update(
        checkpoint=str(ckpt), data=str(root), steps=steps, test_distractors=test_distractors,
        test_seed=test_seed, policy=checkpoint.get("policy_class"),
    )  # fmt: skip
    atomic_write_json(Path(out), summary)
    return summary


def _evaluate(args: argparse.Namespace) -> int:
    summary = evaluate_checkpoint(
        args.ckpt,
        data=args.data,
        trajectories=args.trajectories,
        test_distractors=args.test_distractors,
        test_seed=args.test_seed,
        workers=args.workers,
        steps=args.steps,
        out=args.out,
        progress=not args.quiet,
    )
    print(
        f"success rate {summary['success_rate']:.3f} over {summary['episodes_count']} episodes, "
        f"mean final distance {summary['mean_final_distance'] * 100:.2f} cm; wrote {args.out}"
    )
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
    """Train every config with every seed (skipping finished runs), then tabulate."""
    import subprocess

    from lit_attention.data.cache import atomic_write_bytes, atomic_write_json
    from lit_attention.eval.report import aggregate, load_results, markdown_table

    out = Path(args.out)
    configs = [Path(c) for c in args.config]
    for config in configs:
        if not config.is_file():
            raise UsageError(f"config {config} does not exist")
    rows = []
    for config in configs:
        run_dirs = []
        for seed in args.seeds:
            run_dir = out / config.stem / f"seed{seed}"
            run_dirs.append(run_dir)
            if (run_dir / "result.json").is_file():
                print(f"{config.stem} seed {seed}: done already ({run_dir / 'result.json'})")
                continue
            print(f"{config.stem} seed {seed}: training ...", flush=True)
            command = [
                sys.executable, "-m", "lit_attention", "fit", "--config", str(config),
                "--seed_everything", str(seed), "--trainer.enable_progress_bar", "false",
                "--trainer.logger.init_args.save_dir", str(out),
                "--trainer.logger.init_args.name", config.stem,
                "--trainer.logger.init_args.version", f"seed{seed}", *args.extra,
            ]  # fmt: skip
            if subprocess.run(command).returncode != 0 or not (run_dir / "result.json").is_file():
                raise UsageError(f"training {config} with seed {seed} failed; see the output above")
        rows.append(aggregate(config.stem, load_results(run_dirs)))
    table = markdown_table(rows)
    atomic_write_bytes(out / "results.md", table.encode())
    atomic_write_json(out / "results.json", rows)
    print(table + f"wrote {out / 'results.md'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lit-attention", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    gen = commands.add_parser("generate", help="record expert demonstrations into a dataset")
    gen.add_argument("--scene", default="scene1", help=f"one of {', '.join(SCENES)}")
    gen.add_argument("--distractors", default="scene", help=f"one of {', '.join(DISTRACTOR_MODES)}")
    gen.add_argument("--demos", type=int, default=150, help="number of demonstrations")
    gen.add_argument("--test-trajectories", type=int, default=100, help="held-out test episodes")
    gen.add_argument("--seed", type=int, default=0, help="seed of the demonstrations")
    gen.add_argument("--test-seed", type=int, default=DEFAULT_TEST_SEED, help="seed of the tests")
    gen.add_argument("--width", type=int, default=128, help="image width in pixels")
    gen.add_argument("--height", type=int, default=96, help="image height in pixels")
    gen.add_argument(
        "--supersample", type=int, default=1, help="render k times larger, then area-resize"
    )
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
    ev.add_argument("--test-distractors", default="dataset", help="dataset, scene or random")
    ev.add_argument("--test-seed", type=int, help="draw fresh test trajectories from this seed")
    ev.add_argument("--workers", type=int, default=1, help="rollout processes")
    ev.add_argument("--steps", type=int, default=EPISODE_STEPS, help="actions per episode")
    ev.add_argument("--out", required=True, help="where to write result.json")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=_evaluate)

    rep = commands.add_parser(
        "reproduce", help="train configs over several seeds and tabulate mean +/- std"
    )
    rep.add_argument("--config", action="append", required=True, help="a config (repeatable)")
    rep.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    rep.add_argument("--out", default="results/scene1", help="runs and results.md go here")
    rep.add_argument("extra", nargs="*", help="more `fit` arguments, after `--`")
    rep.set_defaults(func=_reproduce)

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
    _run_lightning(None)


def one_line(error: BaseException) -> str:
    """The line of an error message that names the problem.

    jsonargparse wraps a constructor's ``ValueError`` in a report over every type of a Union
    ("Does not validate against any of the Union subtypes ... - <ours> - Expected NoneType");
    the constructor's own message is the useful one.
    """
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    causes = [line[2:] for line in lines if line.startswith("- ") and "NoneType" not in line]
    return causes[0] if causes else (lines[0] if lines else type(error).__name__)


def _run_lightning(args: Sequence[str] | None) -> int:
    try:
        cli_main(None if args is None else list(args))
    except (UsageError, DatasetError, ValueError) as error:
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 2
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from_command_line = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in LIGHTNING_COMMANDS:
        # Let LightningCLI read sys.argv itself when it is ours: DDP relaunches the same argv.
        return _run_lightning(None if from_command_line else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, DatasetError, ValueError, OSError) as error:
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted; rerun with --resume to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
