"""``SequenceDataModule``: whole demonstrations, padded, for recurrent controllers.

The same cache, splits, ``train_fraction`` and preprocessing as
:class:`~datamodules.demonstrations.DemonstrationDataModule` (every frame is preprocessed once
by :func:`lit_attention.preprocess.network_inputs`); only the batching differs: each batch
holds ``batch_size`` demonstrations (original code: 16), every per-frame tensor becomes
``(B, T, ...)`` padded with zeros to the batch's longest demonstration, and ``mask``
``(B, T)`` marks the real steps. Losses average over those steps only (:func:`masked_mse`).
"""

from __future__ import annotations

import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, RandomSampler, SequentialSampler

from datamodules.demonstrations import DemonstrationDataModule
from datamodules.samplers import TensorDictDataset
from lit_attention import keys

SEQUENCE_BATCH = 16  # demonstrations per batch (original code section 4)


def masked_mse(predicted: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the real steps: ``(B, T, D)`` predictions and targets, ``(B, T)``
    mask; padded steps count for nothing."""
    weights = mask.to(predicted.dtype)[..., None]
    return ((predicted - target).pow(2) * weights).sum() / (weights.sum() * predicted.shape[-1])


class PaddedDemonstrations(Dataset):
    """The demonstrations of a split; indexed by a list of demonstration numbers, it returns
    their frames as one padded batch with its ``mask``."""

    def __init__(self, split: TensorDictDataset):
        demo_index = split.tensors[keys.DEMO_INDEX]
        starts = torch.ones(len(demo_index), dtype=torch.bool)
        starts[1:] = demo_index[1:] != demo_index[:-1]
        bounds = [*torch.nonzero(starts).flatten().tolist(), len(demo_index)]
        self.runs = list(zip(bounds[:-1], bounds[1:], strict=True))
        self.tensors = split.tensors

    def __len__(self) -> int:
        return len(self.runs)

    def __getitem__(self, demos: list[int]) -> dict[str, torch.Tensor]:
        lengths = [self.runs[d][1] - self.runs[d][0] for d in demos]
        steps = max(lengths)
        batch: dict[str, torch.Tensor] = {}
        for key, tensor in self.tensors.items():
            padded = tensor.new_zeros((len(demos), steps, *tensor.shape[1:]))
            for row, demo in enumerate(demos):
                start, end = self.runs[demo]
                padded[row, : end - start] = tensor[start:end]
            batch[key] = padded
        batch[keys.MASK] = torch.arange(steps)[None, :] < torch.tensor(lengths)[:, None]
        return batch


class SequenceDataModule(DemonstrationDataModule):
    """Batches of whole demonstrations ``{input, action, mask, ...}``, each tensor ``(B, T,
    ...)``. Takes every argument of :class:`DemonstrationDataModule`; ``batch_size`` counts
    demonstrations (original code: 16), and ``batch_by_demo`` and ``run_length`` do not
    apply (its batches are always whole demonstrations)."""

    def __init__(self, *args, batch_size: int = SEQUENCE_BATCH, **kwargs):
        for name in ("batch_by_demo", "run_length"):
            if kwargs.get(name):
                raise ValueError(f"{name} does not apply to SequenceDataModule: its batches "
                                 "are always whole demonstrations")  # fmt: skip
        kwargs["batch_by_demo"] = True  # keep each frame's demo_index to find the sequences
        super().__init__(*args, batch_size=batch_size, **kwargs)

    def split_loader(self, name: str, shuffle: bool) -> DataLoader:
        demos = PaddedDemonstrations(self.split(name))
        order = RandomSampler(demos) if shuffle else SequentialSampler(demos)
        sampler = BatchSampler(order, self.batch_size, drop_last=False)
        return DataLoader(demos, sampler=sampler, batch_size=None)
