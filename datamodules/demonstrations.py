"""``DemonstrationDataModule``: frames (full images, crops or relative poses) of a dataset cache.

The cache is read once into memory and every frame is preprocessed once, for the model's
``input_spec``, with :func:`lit_attention.preprocess.network_inputs` (the thesis cached crops
in RAM the same way). Splits are by whole demonstrations, in order: the first 80% train, the
next 10% validate, the last 10% test; ``train_fraction`` takes fewer training demonstrations
from the start of the training block while validation and test stay fixed.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, RandomSampler, SequentialSampler

from lit_attention import keys
from lit_attention.data.cache import Dataset as CacheDataset
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.data.generate import DEFAULT_TEST_SEED, GenerationConfig, generate_dataset
from lit_attention.preprocess import InputSpec, network_inputs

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


def split_demos(num_demos: int, train_fraction: float) -> tuple[range, range, range]:
    """Demo indices of the train, validation and test splits (each at least one demo)."""
    if not 0.05 <= train_fraction <= TRAIN_BLOCK:
        raise ValueError(f"train_fraction {train_fraction} must be in 0.05..{TRAIN_BLOCK}")
    train_end = int(round(TRAIN_BLOCK * num_demos))
    val_end = train_end + max(1, int(round(VAL_BLOCK * num_demos)))
    if train_end < 1 or val_end >= num_demos:
        raise ValueError(
            f"a dataset of {num_demos} demonstrations is too small to split 80/10/10 "
            "(at least 5 are needed)"
        )
    train_count = min(train_end, max(1, int(round(train_fraction * num_demos))))
    return range(0, train_count), range(train_end, val_end), range(val_end, num_demos)


class DemonstrationDataModule(L.LightningDataModule):
    """Frame batches ``{input, action, crop_box?}`` from a dataset cache.

    Args:
        root: dataset directory. If it does not exist it is generated with the options below.
        batch_size: samples per batch (original code: 32).
        train_fraction: fraction of all demonstrations used for training, 0.05..0.8.
        scene: scene to generate when ``root`` is missing.
        distractors: distractor mode to generate (``none``, ``scene``, ``random``).
        demos: demonstrations to generate.
        test_trajectories: test trajectories to generate.
        seed: generation seed of the demonstrations.
        test_seed: generation seed of the test trajectories.
        workers: generation worker processes.
    """

    def __init__(
        self,
        root: str = "data/scene1",
        batch_size: int = BATCH_SIZE,
        train_fraction: float = TRAIN_BLOCK,
        scene: str = "scene1",
        distractors: str = "scene",
        demos: int = 150,
        test_trajectories: int = 100,
        seed: int = 0,
        test_seed: int = DEFAULT_TEST_SEED,
        workers: int = 2,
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
        self.generation = GenerationConfig(
            scene=scene, distractors=distractors, demos=demos,
            test_trajectories=test_trajectories, seed=seed, test_seed=test_seed,
        )  # fmt: skip
        self.workers = workers
        self.input_spec: InputSpec | None = None
        self.dataset: CacheDataset | None = None
        self._splits: dict[str, TensorDictDataset] = {}
        self._prepared_for: InputSpec | None = None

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

    def _resolve_spec(self) -> InputSpec:
        trainer = getattr(self, "trainer", None)
        model = getattr(trainer, "lightning_module", None) if trainer is not None else None
        spec = getattr(model, "input_spec", None) or self.input_spec
        if spec is None:
            raise ValueError("set datamodule.input_spec or attach the datamodule to a Trainer")
        return spec

    def setup(self, stage: str | None = None) -> None:
        spec = self._resolve_spec()
        if self._prepared_for == spec:
            return
        if self.dataset is None:
            self.dataset = open_dataset(self.root)
        arrays = {key: np.asarray(value) for key, value in self.dataset.arrays.items()}
        inputs = network_inputs(
            arrays[keys.IMAGE], arrays[keys.TARGET_PIXEL], arrays[keys.RELATIVE_POSE], spec
        )
        tensors = {key: torch.from_numpy(value) for key, value in inputs.items()}
        tensors[keys.ACTION] = torch.from_numpy(arrays[keys.ACTION].astype(np.float32))
        slices = self.dataset.demo_slices()
        demos = split_demos(len(slices), self.train_fraction)
        for name, indices in zip(("train", "val", "test"), demos, strict=True):
            rows = np.concatenate([np.arange(slices[i].start, slices[i].stop) for i in indices])
            index = torch.from_numpy(rows)
            self._splits[name] = TensorDictDataset({k: v[index] for k, v in tensors.items()})
        self._prepared_for = spec

    def state_dict(self) -> dict:
        # Saved in every checkpoint: evaluation refuses a dataset rendered another way.
        return {} if self.dataset is None else {"render_settings": self.dataset.render_settings}

    def split(self, name: str) -> TensorDictDataset:
        return self._splits[name]

    def train_dataloader(self) -> DataLoader:
        return batch_loader(self._splits["train"], self.batch_size, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return batch_loader(self._splits["val"], self.batch_size, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return batch_loader(self._splits["test"], self.batch_size, shuffle=False)
