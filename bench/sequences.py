"""Benchmark: recurrent Soft Context training, Lightning against a bare PyTorch loop.

Both loops train a fresh ``SoftAttentionPolicy`` (Soft Context, 3.694M parameters) on the
same padded batches of 16 whole demonstrations from the ``SequenceDataModule``, in the
project's default precision, alternating for ``--repeats`` rounds, best kept (the loops of
``bench/train.py``). Budget (bench/budgets.py): Lightning at least 0.9x the bare loop.
Prints an ``ok`` / ``MISSED`` line and exits 1 when the budget is missed; exits 2 with a
one-line error when the dataset is missing.

    python bench/sequences.py [--data data/scene1] [--repeats 2] [--batches 6]
"""

from __future__ import annotations

import argparse
import sys

import torch
from budgets import TRAIN_SEQUENCE_OVERHEAD, check, exit_code, no_dataset
from train import bare_loop, lightning_loop

from datamodules.sequences import SequenceDataModule
from lit_attention.common.precision import BF16_MIXED, default_precision
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.models.soft_attention import SoftAttentionPolicy


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--repeats", type=int, default=2, help="alternating rounds; best kept")
    parser.add_argument("--batches", type=int, default=6, help="timed batches per loop")
    args = parser.parse_args()
    try:
        open_dataset(args.data, verify=False)  # else the DataModule would generate one
    except DatasetError as error:
        return no_dataset(args.data, error)
    datamodule = SequenceDataModule(root=args.data)
    datamodule.use(SoftAttentionPolicy().data_request())
    datamodule.setup("fit")
    precision, reason = default_precision("cpu", SoftAttentionPolicy)
    print(f"precision {precision}: {reason}; {torch.get_num_threads()} threads, "
          f"{datamodule.batch_size} demonstrations a batch")  # fmt: skip
    bare, lit = [], []
    for _ in range(args.repeats):
        torch.manual_seed(0)
        model = SoftAttentionPolicy()
        optimiser = model.configure_optimizers()
        loader = datamodule.train_dataloader()
        bare.append(bare_loop(model, optimiser, loader, args.batches, precision == BF16_MIXED))
        lit.append(lightning_loop(SoftAttentionPolicy(), datamodule, args.batches, precision))
    print(f"soft context: bare {max(bare):.2f}, lightning {max(lit):.2f} demonstrations/s")
    return exit_code([check("train soft context overhead", max(lit) / max(bare),
                            TRAIN_SEQUENCE_OVERHEAD)])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
