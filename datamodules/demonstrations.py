"""``DemonstrationDataModule``: frames (full images, crops or relative poses) of a dataset cache.

The cache is read once into memory and every frame is preprocessed once, for the model's
:class:`~lit_attention.preprocess.DataRequest`, with
:func:`lit_attention.preprocess.network_inputs` (the thesis cached crops in RAM the same way).
Splits are by whole demonstrations (:mod:`lit_attention.data.splits`); demonstrations a DAgger
round added all join the training split.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, replace
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import (
    DataLoader,
)

from datamodules.augment import AUGMENTATIONS, DRQ_PAD, AugmentedLoader
from datamodules.samplers import (
    ConsecutiveFrames,
    DemoBatchSampler,
    TensorDictDataset,
    batch_loader,
)
from lit_attention import keys
from lit_attention.data.cache import Dataset as CacheDataset
from lit_attention.data.cache import DatasetError, open_dataset
from lit_attention.data.config import GENERATION_DEFAULTS, default_demos, default_distractors
from lit_attention.data.generate import (
    GenerationInterrupted,
    generate_dataset,
    generation_notice,
)
from lit_attention.data.splits import TRAIN_BLOCK, minimum_demos, split_demos
from lit_attention.data.writing import atomic_save_npy
from lit_attention.eval.progress import demo_bar
from lit_attention.preprocess import DataRequest, InputSpec, network_inputs

_OPTION_NAMES = {"width": "image_width", "height": "image_height"}
"""DataModule names of generation options (a policy's ``width`` means its input's width)."""
FEATURE_BATCH = 128  # frames per forward pass when computing frozen features

BATCH_SIZE = 32  # original code


class DemonstrationDataModule(L.LightningDataModule):
    """Frame batches ``{input, action, window_box?}`` from a dataset cache.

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
        scene: the dataset's scene (``disc_insertion`` for the disc-insertion task).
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
        task_kind: its task (``reaching`` or ``disc-insertion``).
        target_placement: where its target stands (``fixed``, the table's centre, or
            ``random``, placed anew in each episode; reaching only).
        textures: how its target and table tops are drawn (``detailed`` or ``plain``).
        workers: generation worker processes.
        batch_by_demo: batches of consecutive frames in demonstration order, with each
            frame's ``demo_index``, ``target_pixel`` (in the network input's pixels) and the
            batch positions of its neighbours, for models whose loss spans consecutive frames
            (the DSAE's g_slow); whole demonstrations unless ``run_length`` is set.
        run_length: with ``batch_by_demo``, cut demonstrations into runs of this many frames
            (plus a neighbour frame on each side) and mix runs of many demonstrations in each
            batch; ``None``: whole demonstrations, about one per batch of 32-64 frames.
        augment: training-time augmentation of the input frames: ``none`` or ``shift``
            (DrQ's random shift, :mod:`datamodules.augment`); never at validation or test.
        shift_pad: the largest shift in pixels (DrQ: 4).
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
        task_kind: str | None = None,
        target_placement: str | None = None,
        textures: str | None = None,
        workers: int = 2,
        batch_by_demo: bool = False,
        run_length: int | None = None,
        augment: str = "none",
        shift_pad: int = DRQ_PAD,
    ):
        super().__init__()
        if augment not in AUGMENTATIONS:
            raise ValueError(f"augment {augment!r} is not one of {', '.join(AUGMENTATIONS)}")
        if shift_pad < 1:
            raise ValueError(f"shift_pad must be at least 1, got {shift_pad}")
        if augment != "none" and batch_by_demo:  # its loss compares neighbouring frames
            raise ValueError(
                "augment: shift moves each frame its own way, which batch_by_demo batches "
                "(a DSAE's g_slow) cannot take; use augment: none"
            )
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
            expert_noise=expert_noise, task_kind=task_kind, target_placement=target_placement,
            textures=textures,
        )  # fmt: skip
        self.required = {k: v for k, v in options.items() if v is not None}
        kind = task_kind or GENERATION_DEFAULTS.task_kind  # its own defaults, as `generate`'s
        kind_defaults = {"demos": default_demos(kind), "distractors": default_distractors(kind)}
        self.generation = replace(GENERATION_DEFAULTS, **{**kind_defaults, **self.required})
        resolved = asdict(self.generation)  # as generated: disc insertion has its own scene
        self.required = {key: resolved[key] for key in self.required}
        self.workers = workers
        self.batch_by_demo = batch_by_demo
        self.run_length = run_length
        self.augment, self.shift_pad = augment, shift_pad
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
            if self.generation.demos < minimum_demos():  # refused before it is generated
                raise ValueError(
                    f"--data.demos {self.generation.demos} is too few to split 80/10/10 (at "
                    f"least {minimum_demos()} are needed)"
                )
        except ValueError as error:
            raise DatasetError(
                f"no dataset at {self.root} and cannot generate one: {error}"
            ) from None
        print(generation_notice(self.generation, self.root, self.workers), file=sys.stderr)
        desc = f"generate {self.root}"
        try:
            with demo_bar(desc, self.generation.demos) as progress:
                generate_dataset(
                    self.generation, self.root, workers=self.workers, resume=True,
                    progress=progress,
                )  # fmt: skip
        except KeyboardInterrupt:
            raise GenerationInterrupted(
                f"interrupted while generating {self.root}; the same command resumes it (the "
                "finished demonstrations are kept)"
            ) from None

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
        dataset = self.open()
        near = dataset.task.near_target(arrays[keys.CAMERA_POSE], dataset.target_points())
        tensors[keys.NEAR_TARGET] = torch.from_numpy(near)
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
        cached = _cached_features(path)
        if cached is not None and len(cached) == len(inputs):
            return torch.from_numpy(cached)
        chunks = [
            request.frozen_features(inputs[i : i + FEATURE_BATCH]).cpu()
            for i in range(0, len(inputs), FEATURE_BATCH)
        ]
        features = torch.cat(chunks).float()
        atomic_save_npy(path, features.numpy())
        return features

    def state_dict(self) -> dict:
        # Saved in every checkpoint: evaluation refuses a dataset rendered another way.
        if self.dataset is None:
            return {}
        task = self.dataset.task.to_dict()
        return {"render_settings": self.dataset.render_settings, "task": task}

    def split(self, name: str) -> TensorDictDataset:
        return self._splits[name]

    def split_loader(self, name: str, shuffle: bool) -> DataLoader:
        split = self._splits[name]
        if not self.batch_by_demo:
            return batch_loader(split, self.batch_size, shuffle)
        demo_index = split.tensors[keys.DEMO_INDEX]
        sampler = DemoBatchSampler(demo_index, self.batch_size, shuffle, self.run_length)
        return DataLoader(split, sampler=sampler, batch_size=None)

    def train_dataloader(self) -> DataLoader | AugmentedLoader:
        loader = self.split_loader("train", shuffle=True)
        if self.augment == "none":
            return loader
        if self.request is not None and self.request.frozen_features is not None:
            raise ValueError("augment: shift needs a policy that reads images, not features")
        return AugmentedLoader(loader, self.shift_pad, seed=torch.initial_seed())

    def val_dataloader(self) -> DataLoader:
        return self.split_loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self.split_loader("test", shuffle=False)


def _input_pixels(pixels: np.ndarray, images: np.ndarray, spec: InputSpec) -> np.ndarray:
    """Target pixels of the stored images in the pixels of a full-image network input."""
    scale = np.array([spec.width / images.shape[2], spec.height / images.shape[1]])
    return (np.asarray(pixels, dtype=np.float64) * scale).astype(np.float32)


def _cached_features(path: Path) -> np.ndarray | None:
    """The features cached at ``path``; ``None`` for none, or for a file that does not read
    as an array (computed again and replaced)."""
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
