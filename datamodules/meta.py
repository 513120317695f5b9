"""``MetaDataModule``: the splits and the epoch structure of MetaSTN (thesis chapter 8).

The demonstrations split in order into ``D_train``, ``D_meta`` (the validation data of the
meta step) and a held-out ``val`` split that early stopping and the learning-rate schedule
watch; what remains is the ``test`` split (the original's 40/40/10 leaves 10% unused, the
thesis's 60/30/10 none). One training epoch is a plain pass over ``D_train`` followed by one
meta step per (``D_train``, ``D_meta``) batch pair (original code section 4): the training
iterable yields ``(train_batch, None)`` for the plain pass, then ``(train_batch,
meta_batch)``.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch
from torch.utils.data import DataLoader

from datamodules.demonstrations import DemonstrationDataModule
from datamodules.samplers import batch_loader
from lit_attention.data.splits import TRAIN_BLOCK

META_SPLIT = (0.4, 0.4, 0.1)  # D_train, D_meta, held-out validation (original code section 4)

Batch = dict[str, torch.Tensor]


class MetaEpoch:
    """The batches of one MetaSTN epoch: the plain pass, then the meta pairs."""

    def __init__(self, train: DataLoader, pair_train: DataLoader, meta: DataLoader):
        self.train, self.pair_train, self.meta = train, pair_train, meta

    def __len__(self) -> int:
        return len(self.train) + min(len(self.pair_train), len(self.meta))

    def __iter__(self) -> Iterator[tuple[Batch, Batch | None]]:
        for batch in self.train:
            yield batch, None
        yield from zip(self.pair_train, self.meta, strict=False)  # as many pairs as the shorter


class MetaDataModule(DemonstrationDataModule):
    """Frame batches for MetaSTN. Takes every argument of :class:`DemonstrationDataModule`;
    ``split`` replaces ``train_fraction`` (only its default, 0.8, is accepted).

    Args:
        split: fractions of the demonstrations for ``D_train``, ``D_meta`` and the held-out
            validation split, in that order (original code: 0.4, 0.4, 0.1; the thesis:
            0.6, 0.3, 0.1); the rest is the test split.
    """

    carries_target_pixel = True  # for MetaSTN's val/window_target_distance_px

    def __init__(self, *args, split: tuple[float, float, float] = META_SPLIT, **kwargs):
        if kwargs.get("train_fraction", TRAIN_BLOCK) != TRAIN_BLOCK:  # base.yaml sets 0.8
            raise ValueError(
                f"train_fraction {kwargs['train_fraction']} does not apply to MetaDataModule: "
                "set data.split"
            )
        fractions = tuple(float(f) for f in split)
        if len(fractions) != 3 or min(fractions) <= 0 or sum(fractions) > 1 + 1e-9:
            raise ValueError(
                f"split must be three positive fractions (D_train, D_meta, val) summing to at "
                f"most 1, got {list(split)}"
            )
        super().__init__(*args, **kwargs)
        self.split_fractions = fractions

    def demo_splits(self, num_demos: int) -> dict[str, range]:
        ends = [round(sum(self.split_fractions[: i + 1]) * num_demos) for i in range(3)]
        starts = [0, *ends[:2]]
        splits = {
            name: range(start, end)
            for name, start, end in zip(("train", "meta", "val"), starts, ends, strict=True)
        }
        if any(len(demos) == 0 for demos in splits.values()):
            raise ValueError(
                f"a dataset of {num_demos} demonstrations is too small for the split "
                f"{list(self.split_fractions)}: every part needs at least one demonstration"
            )
        if ends[-1] < num_demos:
            splits["test"] = range(ends[-1], num_demos)
        return splits

    def train_dataloader(self) -> MetaEpoch:
        train, meta = self.split("train"), self.split("meta")
        return MetaEpoch(
            batch_loader(train, self.batch_size, shuffle=True),
            batch_loader(train, self.batch_size, shuffle=True),
            batch_loader(meta, self.batch_size, shuffle=True),
        )

    def test_dataloader(self) -> DataLoader:
        if "test" not in self._splits:
            raise ValueError(f"the split {list(self.split_fractions)} leaves no test split")
        return super().test_dataloader()
