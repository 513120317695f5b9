"""In-memory frame datasets and their samplers: whole index batches at once, consecutive frames
with their neighbours, and batches of demonstrations or of runs cut from them."""

from __future__ import annotations

import torch
from torch.utils.data import (
    BatchSampler,
    DataLoader,
    Dataset,
    RandomSampler,
    Sampler,
    SequentialSampler,
)

from lit_attention import keys


class TensorDictDataset(Dataset):
    """In-memory tensors indexed by a whole batch of indices at once (no per-item collate)."""

    def __init__(self, tensors: dict[str, torch.Tensor]):
        lengths = {len(t) for t in tensors.values()}
        if len(lengths) != 1:
            raise ValueError(f"tensors disagree on length: {lengths}")
        self.tensors = tensors
        self.length = lengths.pop()

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index) -> dict[str, torch.Tensor]:
        return {key: tensor[index] for key, tensor in self.tensors.items()}


def batch_loader(dataset: TensorDictDataset, batch_size: int, shuffle: bool) -> DataLoader:
    """A loader that hands whole index batches to the dataset (fast for in-memory tensors)."""
    sampler = RandomSampler(dataset) if shuffle else SequentialSampler(dataset)
    return DataLoader(
        dataset, sampler=BatchSampler(sampler, batch_size, drop_last=False), batch_size=None
    )


class ConsecutiveFrames(TensorDictDataset):
    """Frames with their ``demo_index``, stored in demonstration order. A batch of indices
    also gets, for each frame, the batch positions of its neighbours in its demonstration
    (``previous_frame``, ``next_frame``): the frame itself at a demonstration's start or end
    (the original's duplicated boundary frames), -1 when the neighbour is not in the batch.
    An index may come as ``(rows, context)``, ``context`` flagging the frames that are only
    there as neighbours of others: theirs are -1 on both sides."""

    def __init__(self, tensors: dict[str, torch.Tensor]):
        super().__init__(tensors)
        demo = tensors[keys.DEMO_INDEX]
        self.starts = torch.ones(len(demo), dtype=torch.bool)
        self.starts[1:] = demo[1:] != demo[:-1]
        self.ends = torch.ones_like(self.starts)
        self.ends[:-1] = self.starts[1:]

    def __getitem__(self, index) -> dict[str, torch.Tensor]:
        index, context = index if isinstance(index, tuple) else (index, [False] * len(index))
        batch = super().__getitem__(index)
        rows = torch.as_tensor(index)
        position = torch.arange(len(rows))
        follows = torch.zeros(len(rows), dtype=torch.bool)  # row j is row j-1's successor
        follows[1:] = (rows[1:] == rows[:-1] + 1) & ~self.starts[rows[1:]]
        before = torch.where(follows, position - 1, -1)
        batch[keys.PREVIOUS_FRAME] = torch.where(self.starts[rows], position, before)
        precedes = torch.zeros_like(follows)
        precedes[:-1] = follows[1:]
        after = torch.where(precedes, position + 1, -1)
        batch[keys.NEXT_FRAME] = torch.where(self.ends[rows], position, after)
        context = torch.as_tensor(context)
        batch[keys.PREVIOUS_FRAME][context] = -1
        batch[keys.NEXT_FRAME][context] = -1
        return batch


class DemoBatchSampler(Sampler[list[int]]):
    """Batches of consecutive frames in demonstration order, for losses over neighbouring
    frames (the DSAE's g_slow).

    Without ``run_length`` a batch packs whole demonstrations up to ``batch_size`` frames (a
    longer demonstration is a batch of its own). With it, every demonstration is cut into
    runs of ``run_length`` frames, each run carrying its neighbour frame on either side as
    context (in the batch, not counted in ``batch_size``), and a batch holds about
    ``batch_size`` frames of runs from different demonstrations, as the original's shuffled
    frame batches did; such a batch comes as ``(rows, context)`` for
    :class:`ConsecutiveFrames`. With ``shuffle`` the batches (or the runs) come in a new
    order each epoch; the number of batches stays the same.
    """

    def __init__(
        self,
        demo_index: torch.Tensor,
        batch_size: int,
        shuffle: bool,
        run_length: int | None = None,
    ):
        if run_length is not None and not 1 <= run_length <= batch_size:
            raise ValueError(f"run_length must be in 1..batch_size={batch_size}, got {run_length}")
        bounds = (torch.nonzero(demo_index[1:] != demo_index[:-1]).flatten() + 1).tolist()
        demos = list(zip([0, *bounds], [*bounds, len(demo_index)], strict=True))
        self.batch_size = batch_size
        self.shuffle = shuffle
        if run_length is None:
            self.runs: list[tuple[list[int], list[bool]]] = []
            self.batches = _pack_demos(demos, batch_size)
        else:
            self.runs = [run for start, end in demos for run in _cut(start, end, run_length)]
            self.own = torch.tensor([context.count(False) for _, context in self.runs])
            self.batches = self._chunk(range(len(self.runs)))

    def _chunk(self, order) -> list[tuple[list[int], list[bool]]]:
        """Runs in ``order``, the k-th batch taking those whose first own frame falls in
        frames ``[k * batch_size, (k + 1) * batch_size)`` of the sequence and the last batch
        the rest, so that every order gives as many batches."""
        order = list(order)
        first = torch.cumsum(self.own[order], 0) - self.own[order]
        count = max(1, int(self.own.sum()) // self.batch_size)
        batch_of = (first // self.batch_size).clamp(max=count - 1).tolist()
        batches: list[tuple[list[int], list[bool]]] = [([], []) for _ in range(count)]
        for run, batch in zip(order, batch_of, strict=True):
            rows, context = self.runs[run]
            batches[batch][0].extend(rows)
            batches[batch][1].extend(context)
        return batches

    def __iter__(self):
        if not self.shuffle:
            return iter(self.batches)
        if not self.runs:
            return (self.batches[i] for i in torch.randperm(len(self.batches)).tolist())
        return iter(self._chunk(torch.randperm(len(self.runs)).tolist()))

    def __len__(self) -> int:
        return len(self.batches)


def _pack_demos(demos: list[tuple[int, int]], batch_size: int) -> list[list[int]]:
    batches: list[list[int]] = []
    for start, end in demos:
        if batches and len(batches[-1]) + end - start <= batch_size:
            batches[-1] += range(start, end)
        else:
            batches.append(list(range(start, end)))
    return batches


def _cut(start: int, end: int, run_length: int) -> list[tuple[list[int], list[bool]]]:
    """Frames ``start..end-1`` of one demonstration as runs of ``run_length``, each with the
    frame before and after it where the demonstration has them, flagged as context."""
    runs = []
    for first in range(start, end, run_length):
        last = min(first + run_length, end)
        before, after = (
            list(range(max(first - 1, start), first)),
            list(range(last, min(last + 1, end))),
        )
        rows = [*before, *range(first, last), *after]
        runs.append((rows, [True] * len(before) + [False] * (last - first) + [True] * len(after)))
    return runs
