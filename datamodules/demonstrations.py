"""``DemonstrationDataModule``: frames (full images, crops or relative poses) of a dataset cache.

The cache is read once into memory and every frame is preprocessed once, for the model's
``input_spec``, with :func:`lit_attention.preprocess.network_inputs` (the thesis cached crops
in RAM the same way). Splits are by whole demonstrations, in order: the first 80% train, the
next 10% validate, the last 10% test; ``train_fraction`` takes fewer training demonstrations
from the start of the training block while validation and test stay fixed.
"""

from __future__ import annotations

from collections.abc import Callable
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
from lit_attention.preprocess import InputSpec, network_inputs

_OPTION_NAMES = {"width": "image_width", "height": "image_height"}
"""DataModule names of generation options (a policy's ``width`` means its input's width)."""
FrozenFeatures = Callable[[torch.Tensor], torch.Tensor]
"""A policy's frozen feature extractor: network-input images to features, computed once."""
FEATURE_BATCH = 128  # frames per forward pass when computing frozen features
WindowCentres = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""A policy's ``window_centres(images, target_pixels)``: where each crop is centred."""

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


class DemoBatchSampler(Sampler[list[int]]):
    """Batches of whole demonstrations, each in frame order, packed in order up to
    ``batch_size`` frames (a longer demonstration is a batch of its own); with ``shuffle``
    the batches come in a new order each epoch. For losses over consecutive frames (g_slow).
    """

    def __init__(self, demo_index: torch.Tensor, batch_size: int, shuffle: bool):
        bounds = (torch.nonzero(demo_index[1:] != demo_index[:-1]).flatten() + 1).tolist()
        self.batches: list[list[int]] = []
        for start, end in zip([0, *bounds], [*bounds, len(demo_index)], strict=True):
            if self.batches and len(self.batches[-1]) + end - start <= batch_size:
                self.batches[-1] += range(start, end)
            else:
                self.batches.append(list(range(start, end)))
        self.shuffle = shuffle

    def __iter__(self):
        order = torch.randperm(len(self.batches)).tolist() if self.shuffle else range(len(self))
        return (self.batches[i] for i in order)

    def __len__(self) -> int:
        return len(self.batches)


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
    Before ``setup`` the policy's ``input_spec`` and ``window_centres`` are set (the CLI does
    it; ``window_centres`` defaults to the target pixel), and for a policy on a frozen
    network its ``frozen_features`` and ``feature_key``: every frame's features are then
    computed once and cached in ``ROOT/features/KEY.npy`` (a new key for new weights).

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
        workers: generation worker processes.
        batch_by_demo: batches of whole demonstrations in frame order, with each frame's
            ``demo_index`` and ``target_pixel`` (in the network input's pixels), for models
            whose loss spans consecutive frames (the DSAE's g_slow).
    """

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
        workers: int = 2,
        batch_by_demo: bool = False,
    ):
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        if not 0.05 <= train_fraction <= TRAIN_BLOCK:
            raise ValueError(f"train_fraction {train_fraction} must be in 0.05..{TRAIN_BLOCK}")
        self.save_hyperparameters()
        self.root = Path(root)
        self.batch_size = batch_size
        self.train_fraction = train_fraction
        options = dict(
            scene=scene, distractors=distractors, demos=demos,
            test_trajectories=test_trajectories, seed=seed, test_seed=test_seed,
            width=image_width, height=image_height, supersample=supersample,
        )  # fmt: skip
        self.required = {k: v for k, v in options.items() if v is not None}
        self.generation = replace(GENERATION_DEFAULTS, **self.required)
        self.workers = workers
        self.batch_by_demo = batch_by_demo
        self.input_spec: InputSpec | None = None
        self.window_centres: WindowCentres | None = None
        self.frozen_features: FrozenFeatures | None = None
        self.feature_key: str | None = None
        self.dataset: CacheDataset | None = None
        self._splits: dict[str, TensorDictDataset] = {}
        self._prepared_for: tuple[InputSpec, str | None] | None = None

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

    def setup(self, stage: str | None = None) -> None:
        spec = self.input_spec
        if spec is None:
            raise ValueError("set datamodule.input_spec (the policy's) before setup")
        if self._prepared_for == (spec, self.feature_key):
            return
        arrays = {key: np.asarray(value) for key, value in self.open().arrays.items()}
        images, pixels = arrays[keys.IMAGE], arrays[keys.TARGET_PIXEL]
        centres = pixels if self.window_centres is None else self.window_centres(images, pixels)
        inputs = network_inputs(images, centres, arrays[keys.RELATIVE_POSE], spec)
        tensors = {key: torch.from_numpy(value) for key, value in inputs.items()}
        if self.frozen_features is not None:
            tensors[keys.INPUT] = self._features(tensors.pop(keys.INPUT))
        tensors[keys.ACTION] = torch.from_numpy(arrays[keys.ACTION].astype(np.float32))
        if self.batch_by_demo:
            tensors[keys.DEMO_INDEX] = torch.from_numpy(arrays[keys.DEMO_INDEX].astype(np.int64))
            tensors[keys.TARGET_PIXEL] = torch.from_numpy(_input_pixels(pixels, images, spec))
        slices = self.dataset.demo_slices()
        demos = split_demos(len(slices), self.train_fraction)
        for name, indices in zip(("train", "val", "test"), demos, strict=True):
            rows = np.concatenate([np.arange(slices[i].start, slices[i].stop) for i in indices])
            index = torch.from_numpy(rows)
            self._splits[name] = TensorDictDataset({k: v[index] for k, v in tensors.items()})
        self._prepared_for = (spec, self.feature_key)

    def _features(self, inputs: torch.Tensor) -> torch.Tensor:
        """Frozen features of every frame, read from the cache or computed and cached."""
        if self.feature_key is None:
            raise ValueError("set datamodule.feature_key with datamodule.frozen_features")
        path = self.root / "features" / f"{self.feature_key}.npy"
        if path.is_file():
            cached = np.load(path, allow_pickle=False)
            if len(cached) == len(inputs):
                return torch.from_numpy(cached)
        chunks = [
            self.frozen_features(inputs[i : i + FEATURE_BATCH]).cpu()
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
        sampler = DemoBatchSampler(split.tensors[keys.DEMO_INDEX], self.batch_size, shuffle)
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
