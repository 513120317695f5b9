"""The ``lit-attention`` command: the argparse front end (each subcommand's thin call is in
:mod:`lit_attention.cli.commands`; ``fit``, ``validate`` and ``test`` go to the LightningCLI
of :mod:`lit_attention.runs.training`). Bad input ends in one ``error: ...`` line, exit 2."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from lit_attention.cli import commands
from lit_attention.cli.evaluation_args import add_evaluate, add_robustness
from lit_attention.common.errors import LIGHTNING_COMMANDS, config_error_line, one_line
from lit_attention.data.config import GENERATION_DEFAULTS
from lit_attention.data.splits import minimum_demos
from lit_attention.eval.episodes import TEST_DISTRACTORS
from lit_attention.eval.relabel import DAGGER_SEED, VALIDATION_EPISODES
from lit_attention.report.thesis_tables import REPORT_TABLES
from lit_attention.sim import disc_insertion
from lit_attention.sim.expert import MAX_NOISE
from lit_attention.sim.scenes import DISTRACTOR_MODES, SCENES, TARGET_PLACEMENTS
from lit_attention.sim.task import MAX_SUPERSAMPLE, TASK_KINDS
from lit_attention.sim.textures import TEXTURES

DESCRIPTION = (
    "Imitation learning with visual attention for robot control: record expert "
    "demonstrations in PyBullet, train behavioural-cloning policies with and without "
    "attention, evaluate them closed-loop, and reproduce the thesis's tables."
)


class OneLineErrors(argparse.ArgumentParser):
    """Bad arguments end with one ``error:`` line and exit status 2, as every other bad input
    does, instead of argparse's usage block (``--help`` still shows it)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


class DefaultsHelp(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` shows each option's default, unless its help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        unset = action.default is None or action.default is False  # (not 0)
        if "default" in text or unset or action.default == argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrors(prog="lit-attention", description=DESCRIPTION)
    seed = commands.seed_value
    subcommands = parser.add_subparsers(dest="command", required=True)

    gen = subcommands.add_parser("generate", help="record expert demonstrations into a dataset")
    d = GENERATION_DEFAULTS
    gen.add_argument(
        "--task", default=d.task_kind,
        help=f"one of {', '.join(TASK_KINDS)} (disc insertion: a Panda's wrist camera)",
    )  # fmt: skip
    gen.add_argument("--scene", default=d.scene, help=f"one of {', '.join(SCENES)} (reaching)")
    gen.add_argument(
        "--distractors",
        help=f"one of {', '.join(DISTRACTOR_MODES)} (disc insertion: none or random; default: "
        "scene for reaching, none for disc insertion)",
    )
    gen.add_argument(
        "--target-placement", default=d.target_placement,
        help=f"one of {', '.join(TARGET_PLACEMENTS)}: the target at the table's centre (the "
        "thesis) or, for reaching, placed anew in each episode at x, y ~ U(-0.25, 0.25) m (the "
        "start offset relative to it), with random-yaw also turned, yaw ~ U(0, 2 pi)",
    )  # fmt: skip
    gen.add_argument(
        "--demos", type=int,
        help=f"number of demonstrations, at least {minimum_demos()} (a dataset is split "
        f"80/10/10 by demonstrations; default: {d.demos} for reaching, "
        f"{disc_insertion.DEMONSTRATIONS} for disc insertion)",
    )  # fmt: skip
    gen.add_argument("--test-trajectories", type=int, default=d.test_trajectories,
                     help="held-out test episodes (0: none; evaluate then needs "
                     "--test-seed)")  # fmt: skip
    gen.add_argument("--seed", type=seed, default=d.seed, help="seed of the demonstrations")
    gen.add_argument("--test-seed", type=seed, default=d.test_seed, help="seed of the tests")
    gen.add_argument("--textures", default=d.textures, help=f"one of {', '.join(TEXTURES)}: the "
                     "target and table tops detailed, or plain")  # fmt: skip
    gen.add_argument("--width", type=int, default=d.width, help="image width in pixels")
    gen.add_argument("--height", type=int, default=d.height, help="image height in pixels")
    gen.add_argument(
        "--supersample", type=int, default=d.supersample,
        help=f"render k times larger, then area-resize: 1..{MAX_SUPERSAMPLE} (5: the thesis's "
        "640x480 stored at 128x96)",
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
    gen.set_defaults(func=commands.generate)

    ins = subcommands.add_parser("inspect", help="print statistics and write a preview montage")
    ins.add_argument("root", help="dataset directory")
    ins.add_argument("--preview", help="write a PNG montage of first frames here")
    ins.add_argument("--preview-demos", type=int, default=8, help="demos in the montage")
    ins.add_argument("--json", action="store_true", help="print the summary as JSON")
    ins.add_argument("--no-verify", action="store_true", help="skip checksum verification")
    ins.set_defaults(func=commands.inspect)

    add_evaluate(subcommands, seed)
    add_robustness(subcommands)

    rep = subcommands.add_parser(
        "reproduce", help="train configs over several seeds and tabulate mean +/- std"
    )
    rep.add_argument("--config", action="append", help="a config (repeatable)")
    rep.add_argument("--plan", help="a plan file (configs/plans/thesis.yaml) instead of "
                     "--config: train and test only the cells the records lack, then render "
                     "docs/results")  # fmt: skip
    rep.add_argument("--only", action="append", metavar="TABLE",
                     help="with --plan: one table's cells (repeatable)")  # fmt: skip
    rep.add_argument("--jobs", type=int, default=1,
                     help="with --plan: cells run at once on this machine (default 1)")  # fmt: skip
    rep.add_argument("--records", default="docs/records.jsonl",
                     help="with --plan: the record store it reads and appends to (tables: "
                     "results/ beside it)")  # fmt: skip
    rep.add_argument("--dry-run", action="store_true",
                     help="with --plan: list the missing cells and their cost only")  # fmt: skip
    rep.add_argument("--override", action="append",
                     help="an override config applied after each config, one grid row each "
                     "(repeatable)")  # fmt: skip
    rep.add_argument("--seeds", type=seed, nargs="+", default=[0, 1, 2], help="training seeds")
    rep.add_argument("--test-distractors", nargs="+", default=["dataset"],
                     help="evaluate every best checkpoint under each of "
                     f"{', '.join(TEST_DISTRACTORS)} (dataset, the test each fit runs, is "
                     "always among them)")  # fmt: skip
    rep.add_argument("--out", help="runs and results.md go here (default: results/scene1; "
                     "with --plan, results/plan)")  # fmt: skip
    rep.add_argument("--storage", help="an Optuna RDB URL (e.g. postgresql://...): share the "
                     "grid's cells with every worker started with the same command (--out on "
                     "a shared file system)")  # fmt: skip
    rep.add_argument("--worker", action="store_true", help="with --storage: work on the "
                     "shared grid's cells, leave the table to the others")  # fmt: skip
    rep.add_argument("--heartbeat", type=int, metavar="SECONDS", help="with --storage: how "
                     "often a worker reports alive (default: once a minute); a cell whose "
                     "worker is silent three times as long is queued again")  # fmt: skip
    rep.add_argument("extra", nargs="*", help="more `fit` arguments, after `--`")
    rep.set_defaults(func=commands.reproduce)

    report = subcommands.add_parser(
        "report", help="render the thesis's tables from result.json files, with statistics"
    )
    report.add_argument("results", nargs="+", help="result.json files, folders holding "
                        "them, or a report's records.jsonl")  # fmt: skip
    report.add_argument("--out", default="report", help="the tables, figures and records go here")
    report.add_argument("--table", action="append", dest="tables", help="a table to render "
                        f"(repeatable; default all: {', '.join(REPORT_TABLES)})")  # fmt: skip
    report.add_argument("--data-root", help="where the results' relative dataset paths start "
                        "(default: here)")  # fmt: skip
    report.add_argument("--readme", help="also put the headline table between this file's "
                        "'<!-- report: headline -->' and '<!-- /report: headline -->' lines "
                        "(README.md)")  # fmt: skip
    report.set_defaults(func=commands.report)

    dg = subcommands.add_parser(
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
        "--seed", type=seed, default=DAGGER_SEED,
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
    dg.set_defaults(func=commands.dagger)

    sw = subcommands.add_parser(
        "sweep", help="Optuna sweep of a crop network's window size or of its DSAE keypoint",
        epilog="more `fit` arguments for every trial follow `--` (-- --data.root DIR ...)",
    )  # fmt: skip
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
    sw.add_argument("--seed", type=seed, default=0, help="sampler seed")
    sw.add_argument("--no-evaluate", action="store_true", help="skip the best trial's rollouts")
    sw.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    sw.set_defaults(func=commands.sweep, extra=[])  # `fit` arguments after `--` (see main)

    rl = subcommands.add_parser("rl-crop", help="train the RL cropping agent (SAC or PPO)")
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
    rl.add_argument("--seed", type=seed, default=0, help="agent and inner-network seed")
    rl.add_argument("--buffer-size", type=int, help="SAC replay buffer (default: 1e6)")
    rl.set_defaults(func=commands.rl_crop)

    for name in LIGHTNING_COMMANDS:
        help = f"LightningCLI {name} (see `lit-attention {name} --help`)"
        subcommands.add_parser(name, help=help)
    for command in (parser, *subcommands.choices.values()):
        command.formatter_class = DefaultsHelp
        command.allow_abbrev = False  # `--demo 10` is refused, not read as --demos
        command.set_defaults(parser=command)  # the innermost one: its --help for a stray option
    return parser


def lightning_main() -> None:
    """Entry point of the ``lightning`` console script: ``lightning fit --config X.yaml``."""
    argv = sys.argv[1:]
    if argv and argv[0] not in (*LIGHTNING_COMMANDS, "-h", "--help", "--version"):
        choices = ", ".join(LIGHTNING_COMMANDS)
        print(f"error: unknown subcommand {argv[0]!r}; choose one of {choices}", file=sys.stderr)
        sys.exit(2)
    sys.exit(_run_lightning(None))


def _run_lightning(args: Sequence[str] | None) -> int:
    errors = commands.lightning_errors()
    try:
        from lit_attention.runs.training import cli_main

        cli_main(None if args is None else list(args))
    except errors as error:
        given = sys.argv[1:] if args is None else list(args)
        print(f"error: {config_error_line(error, given)}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, SystemExit) as stop:
        if not interrupted(stop):
            raise
        print(f"error: {commands.fit_interrupted(stop)}", file=sys.stderr)
        return 130
    return 0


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
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        args.parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if extra:
        args.extra = extra
    try:
        return args.func(args)
    except BrokenPipeError:  # the reader left (`inspect DATA | head`): nothing more to say
        _silence_stdout()
        return 0
    except commands.user_errors() as error:
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, SystemExit) as stop:
        if not interrupted(stop):
            raise
        again = "--resume" if args.command == "generate" else "the same command"
        print(f"error: interrupted; rerun with {again} to continue", file=sys.stderr)
        return 130


def interrupted(stop: BaseException) -> bool:
    """Ctrl-C: a KeyboardInterrupt, or the ``sys.exit(1)`` Lightning's fit raises in its place
    once it has shut down."""
    return isinstance(stop, KeyboardInterrupt) or isinstance(stop.__context__, KeyboardInterrupt)


def _silence_stdout() -> None:
    """Point stdout at the null device, so the interpreter's final flush of the closed pipe
    does not print a second error."""
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, sys.stdout.fileno())
    os.close(null)


if __name__ == "__main__":
    sys.exit(main())
