"""``DemonstrationDataModule``: frames (full images, crops or relative poses) of a dataset cache.

The cache is read once into memory and every frame is preprocessed once, for the model's
``input_spec``, with :func:`lit_attention.preprocess.network_inputs` (the thesis cached crops
in RAM the same way). Splits are by whole demonstrations, in order: the first 80% train, the
next 10% validate, the last 10% test; ``train_fraction`` takes fewer training demonstrations
from the start of the training block while validation and test stay fixed.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import lightning as L
import numpy as np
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
from lit_attention.data.cache import Dataset as CacheDataset
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.data.generate import GENERATION_DEFAULTS, generate_dataset
from lit_attention.preprocess import DataRequest, InputSpec, network_inputs
from lit_attention.sim.expert import in_slowdown_radius
from lit_attention.sim.scenes import get_scene

_OPTION_NAMES = {"width": "image_width", "height": "image_height"}
"""DataModule names of generation options (a policy's ``width`` means its input's width)."""
FEATURE_BATCH = 128  # frames per forward pass when computing frozen features

TRAIN_BLOCK = 0.8  # 80/10/10 split by whole demonstrations, in order (original code)
VAL_BLOCK = 0.1
BATCH_SIZE = 32  # original code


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


def _block_ends(num_demos: int) -> tuple[int, int]:
    train_end = int(round(TRAIN_BLOCK * num_demos))
    return train_end, train_end + max(1, int(round(VAL_BLOCK * num_demos)))


def minimum_demos() -> int:
    """The fewest demonstrations that give every split at least one."""
    n = 1
    while not (_block_ends(n)[0] >= 1 and _block_ends(n)[1] < n):
        n += 1
    return n


def split_demos(num_demos: int, train_fraction: float) -> tuple[range, range, range]:
    """Demo indices of the train, validation and test splits (each at least one demo)."""
    if not 0.05 <= train_fraction <= TRAIN_BLOCK:
        raise ValueError(f"train_fraction {train_fraction} must be in 0.05..{TRAIN_BLOCK}")
    train_end, val_end = _block_ends(num_demos)
    if train_end < 1 or val_end >= num_demos:
        raise ValueError(
            f"a dataset of {num_demos} demonstrations is too small to split 80/10/10 "
            f"(at least {minimum_demos()} are needed)"
        )
    train_count = min(train_end, max(1, int(round(train_fraction * num_demos))))
    return range(0, train_count), range(train_end, val_end), range(val_end, num_demos)


class DemonstrationDataModule(L.LightningDataModule):
    """Frame batches ``{input, action, crop_box?}`` from a dataset cache.

    The generation options describe the dataset at ``root``: a missing one is generated with
    them (``None``: the ``generate`` default), and an existing one whose manifest differs from
    an option that is set is refused, naming both values.
    Before ``setup`` the model's :class:`~lit_attention.preprocess.DataRequest` is handed over
    with :meth:`use` (the CLI does it): what the network reads, where its windows go (default:
    the target pixel), and for a policy on a frozen network its ``frozen_features``, computed
    once per frame and cached in ``ROOT/features/KEY.npy`` under its ``feature_key``.

    Args:
        root: dataset directory.
        batch_size: samples per batch (original code: 32).
        train_fraction: fraction of all demonstrations used for training, 0.05..0.8.
        scene: the dataset's scene.
        distractors: its distractor mode (``none``, ``scene``, ``random``).
        demos: its number of demonstrations.
        test_trajectories: its number of test trajectories.
        seed: generation seed of the demonstrations.
        test_seed: generation seed of the test trajectories.
        image_width: image width in pixels.
        image_height: image height in pixels.
        supersample: render oversampling of the images.
        expert_noise: its DART noise (the executed action's noise std as a multiple of the
            label's norm; 0 is the thesis's clean demonstrations).
        workers: generation worker processes.
        batch_by_demo: batches of consecutive frames in demonstration order, with each
            frame's ``demo_index``, ``target_pixel`` (in the network input's pixels) and the
            batch positions of its neighbours, for models whose loss spans consecutive frames
            (the DSAE's g_slow); whole demonstrations unless ``run_length`` is set.
        run_length: with ``batch_by_demo``, cut demonstrations into runs of this many frames
            (plus a neighbour frame on each side) and mix runs of many demonstrations in each
            batch; ``None``: whole demonstrations, about one per batch of 32-64 frames.
    """

    carries_target_pixel = False
    """Whether batches carry ``target_pixel`` (in the network input's pixels) for a metric of
    where a policy looks; policies never read it (``batch_by_demo`` batches always do)."""

    def __init__(
        self,
        root: str = "data/scene1",
        batch_size: int = BATCH_SIZE,
        train_fraction: float = TRAIN_BLOCK,
        scene: str | None = None,
        distractors: str | None = None,
        demos: int | None = None,
        test_trajectories: int | None = None,
        seed: int | None = None,
        test_seed: int | None = None,
        image_width: int | None = None,
        image_height: int | None = None,
        supersample: int | None = None,
        expert_noise: float | None = None,
        workers: int = 2,
        batch_by_demo: bool = False,
        run_length: int | None = None,
    ):
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        if not 0.05 <= train_fraction <= TRAIN_BLOCK:
            raise ValueError(f"train_fraction {train_fraction} must be in 0.05..{TRAIN_BLOCK}")
        if run_length is not None and not (batch_by_demo and 1 <= run_length <= batch_size):
            raise ValueError(
                f"run_length {run_length} needs batch_by_demo: true and must be in "
                f"1..batch_size={batch_size}"
            )
        self.save_hyperparameters()
        self.root = Path(root)
        self.batch_size = batch_size
        self.train_fraction = train_fraction
        options = dict(
            scene=scene, distractors=distractors, demos=demos,
            test_trajectories=test_trajectories, seed=seed, test_seed=test_seed,
            width=image_width, height=image_height, supersample=supersample,
            expert_noise=expert_noise,
        )  # fmt: skip
        self.required = {k: v for k, v in options.items() if v is not None}
        self.generation = replace(GENERATION_DEFAULTS, **self.required)
        self.workers = workers
        self.batch_by_demo = batch_by_demo
        self.run_length = run_length
        self.request: DataRequest | None = None
        self.dataset: CacheDataset | None = None
        self._splits: dict[str, TensorDictDataset] = {}
        self._prepared_for: DataRequest | None = None

    def use(self, request: DataRequest) -> None:
        """Prepare batches for a model's :class:`~lit_attention.preprocess.DataRequest`."""
        self.request = request

    # --- data ---------------------------------------------------------------------------
    def prepare_data(self) -> None:
        """Generate the dataset when ``root`` does not exist yet (rank 0 only)."""
        if self.root.exists():
            return
        try:
            self.generation.validate()
        except ValueError as error:
            raise DatasetError(
                f"no dataset at {self.root} and cannot generate one: {error}"
            ) from None
        generate_dataset(self.generation, self.root, workers=self.workers, resume=True)

    def open(self) -> CacheDataset:
        """The dataset at ``root``, checked against the generation options."""
        if self.dataset is None:
            dataset = open_dataset(self.root)
            self._check_matches(dataset)
            self.dataset = dataset
        return self.dataset

    def _check_matches(self, dataset: CacheDataset) -> None:
        stored = dataset.manifest["generator"]
        for key, wanted in self.required.items():
            if key in stored and stored[key] != wanted:
                option = _OPTION_NAMES.get(key, key)
                raise DatasetError(
                    f"the dataset at {self.root} was generated with {key}={stored[key]!r} but "
                    f"the config says data.{option}={wanted!r}; point data.root at a dataset "
                    f"generated with these options, or change data.{option}"
                )

    def _window_centres(self, images: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """The policy's window centres, one demonstration at a time (the target pixel when
        the policy names none)."""
        locate = self.request.window_centres
        if locate is None:
            return pixels
        slices = self.open().demo_slices()
        return np.concatenate([locate(images[s], pixels[s]) for s in slices])

    def setup(self, stage: str | None = None) -> None:
        request = self.request
        if request is None:
            raise ValueError("call datamodule.use(model.data_request()) before setup")
        if self._prepared_for == request:
            return
        spec = request.input
        arrays = {key: np.asarray(value) for key, value in self.open().arrays.items()}
        images, pixels = arrays[keys.IMAGE], arrays[keys.TARGET_PIXEL]
        centres = self._window_centres(images, pixels)
        inputs = network_inputs(images, centres, arrays[keys.RELATIVE_POSE], spec)
        tensors = {key: torch.from_numpy(value) for key, value in inputs.items()}
        if request.frozen_features is not None:
            tensors[keys.INPUT] = self._features(tensors.pop(keys.INPUT), request)
        tensors[keys.ACTION] = torch.from_numpy(arrays[keys.ACTION].astype(np.float32))
        target_point = get_scene(self.open().scene).target_point
        positions = arrays[keys.CAMERA_POSE][:, :3]
        tensors[keys.NEAR_TARGET] = torch.from_numpy(in_slowdown_radius(positions, target_point))
        if self.batch_by_demo:
            tensors[keys.DEMO_INDEX] = torch.from_numpy(arrays[keys.DEMO_INDEX].astype(np.int64))
        if self.batch_by_demo or self.carries_target_pixel:
            tensors[keys.TARGET_PIXEL] = torch.from_numpy(_input_pixels(pixels, images, spec))
        slices = self.dataset.demo_slices()
        for name, indices in self._splits_with_added(len(slices)).items():
            rows = np.concatenate(
                [np.arange(slices[i].start, slices[i].stop) for i in indices], dtype=np.int64
            )
            index = torch.from_numpy(rows)
            split = {k: v[index] for k, v in tensors.items()}
            self._splits[name] = (ConsecutiveFrames if self.batch_by_demo else TensorDictDataset)(
                split
            )
        self._prepared_for = request

    def _splits_with_added(self, num_demos: int) -> dict[str, list[int] | range]:
        """:meth:`demo_splits` of the generated demonstrations; demonstrations added to the
        dataset later (DAgger) all join the training split, so the other splits stay the
        generated dataset's."""
        generated = self.open().base_demos
        splits: dict[str, list[int] | range] = dict(self.demo_splits(generated))
        if generated < num_demos:
            splits["train"] = [*splits["train"], *range(generated, num_demos)]
        return splits

    def demo_splits(self, num_demos: int) -> dict[str, range]:
        """The demonstrations of each named split: train, val and test, 80/10/10 in order
        with ``train_fraction`` of the training block. DataModules with other splits
        override it."""
        demos = split_demos(num_demos, self.train_fraction)
        return dict(zip(("train", "val", "test"), demos, strict=True))

    def _features(self, inputs: torch.Tensor, request: DataRequest) -> torch.Tensor:
        """Frozen features of every frame, read from the cache or computed and cached."""
        path = self.root / "features" / f"{request.feature_key}.npy"
        if path.is_file():
            cached = np.load(path, allow_pickle=False)
            if len(cached) == len(inputs):
                return torch.from_numpy(cached)
        chunks = [
            request.frozen_features(inputs[i : i + FEATURE_BATCH]).cpu()
            for i in range(0, len(inputs), FEATURE_BATCH)
        ]
        features = torch.cat(chunks).float()
        path.parent.mkdir(exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        with open(tmp, "wb") as handle:
            np.save(handle, features.numpy(), allow_pickle=False)
        tmp.replace(path)
        return features

    def state_dict(self) -> dict:
        # Saved in every checkpoint: evaluation refuses a dataset rendered another way.
        if self.dataset is None:
            return {}
        task = self.dataset.task.to_dict()
        return {"render_settings": self.dataset.render_settings, "task": task}

    def split(self, name: str) -> TensorDictDataset:
        return self._splits[name]

    def _loader(self, name: str, shuffle: bool) -> DataLoader:
        split = self._splits[name]
        if not self.batch_by_demo:
            return batch_loader(split, self.batch_size, shuffle)
        demo_index = split.tensors[keys.DEMO_INDEX]
        sampler = DemoBatchSampler(demo_index, self.batch_size, shuffle, self.run_length)
        return DataLoader(split, sampler=sampler, batch_size=None)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)


def _input_pixels(pixels: np.ndarray, images: np.ndarray, spec: InputSpec) -> np.ndarray:
    """Target pixels of the stored images in the pixels of a full-image network input."""
    scale = np.array([spec.width / images.shape[2], spec.height / images.shape[1]])
    return (np.asarray(pixels, dtype=np.float64) * scale).astype(np.float32)
