"""The ``lit-attention`` command: the one place where the packages are wired together.

Subcommands: ``generate`` and ``inspect`` (datasets). Bad input ends with a one-line
``error: ...`` on stderr and exit status 2, leaving whatever is on disk untouched.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.data.generate import DEFAULT_TEST_SEED, GenerationConfig, generate_dataset
from lit_attention.sim.scenes import DISTRACTOR_MODES, SCENES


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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, DatasetError, ValueError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted; rerun with --resume to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
