"""The sequence DataModule: whole demonstrations, padded, masked; the frame DataModule's data."""

from __future__ import annotations

import pytest
import torch

from datamodules.demonstrations import DemonstrationDataModule
from datamodules.sequences import PaddedDemonstrations, SequenceDataModule, masked_mse
from lit_attention import keys
from lit_attention.preprocess import DataRequest, InputSpec

CROP = InputSpec("crop", 32, 24, coord=True)


def prepared(module_class, root, **kwargs):
    datamodule = module_class(root=str(root), **kwargs)
    datamodule.use(DataRequest(CROP))
    datamodule.setup("fit")
    return datamodule


def test_sequence_batches_are_whole_padded_demonstrations_of_the_frame_splits(tiny_dataset):
    frames = prepared(DemonstrationDataModule, tiny_dataset)
    sequences = prepared(SequenceDataModule, tiny_dataset, batch_size=3)
    for name in ("train", "val"):
        demos = PaddedDemonstrations(sequences.split(name))
        batches = [demos[list(range(i, min(i + 3, len(demos))))] for i in range(0, len(demos), 3)]
        split = frames.split(name).tensors
        lengths = torch.cat([batch[keys.MASK].sum(dim=1) for batch in batches])
        assert lengths.sum() == len(split[keys.ACTION])  # every frame once
        real = torch.cat([b[keys.INPUT][b[keys.MASK]] for b in batches])
        assert torch.equal(real, split[keys.INPUT])  # in order, the same preprocessing
        for batch in batches:
            assert batch[keys.INPUT].shape[2:] == (5, 24, 32) and len(batch[keys.MASK]) <= 3
            assert (batch[keys.ACTION][~batch[keys.MASK]] == 0).all()  # padding is zeros
            demos = batch[keys.DEMO_INDEX][batch[keys.MASK]].unique()
            assert len(demos) == len(batch[keys.MASK])  # one demonstration per row
    shuffled = torch.cat([b[keys.MASK].sum(dim=1) for b in sequences.train_dataloader()])
    train = PaddedDemonstrations(sequences.split("train"))
    assert sorted(shuffled.tolist()) == sorted(end - start for start, end in train.runs)
    val = list(sequences.val_dataloader())
    assert torch.equal(torch.cat([b[keys.INPUT][b[keys.MASK]] for b in val]), split[keys.INPUT])


def test_masked_mse_counts_only_the_real_steps():
    target = torch.zeros(2, 3, 6)
    predicted = torch.ones(2, 3, 6)
    mask = torch.tensor([[True, True, False], [True, False, False]])
    predicted[0, 2] = predicted[1, 1:] = 100.0  # padded steps: ignored
    assert masked_mse(predicted, target, mask) == 1.0


def test_the_sequence_batch_size_counts_demonstrations(tiny_dataset):
    sequences = prepared(SequenceDataModule, tiny_dataset)
    assert sequences.batch_size == 16  # original code: 16 demonstrations
    (batch,) = list(sequences.train_dataloader())  # 8 training demonstrations: one batch
    assert len(batch[keys.MASK]) == len(sequences.split("train").tensors[keys.DEMO_INDEX].unique())


def frames_of(datamodule, name: str) -> torch.Tensor:
    """The dataset rows of a split, from its demonstrations."""
    slices = datamodule.open().demo_slices()
    demos = datamodule.demo_splits(len(slices))[name]
    return torch.cat([torch.arange(slices[d].start, slices[d].stop) for d in demos])


def _validated(policy, datamodule) -> dict[str, float]:
    import lightning as L

    trainer = L.Trainer(
        accelerator="cpu", logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False,
    )  # fmt: skip
    (metrics,) = trainer.validate(policy, datamodule=datamodule, verbose=False)
    return metrics


@pytest.mark.parametrize("sequences", [False, True], ids=["frames", "sequences"])
def test_validation_errors_split_at_the_experts_slow_down_radius(sequences, tiny_dataset):
    from lit_attention.data.cache import open_dataset
    from lit_attention.models.hard_attention import HardAttentionPolicy
    from lit_attention.models.recurrent import RecurrentBaseline
    from lit_attention.sim.expert import SLOWDOWN_RADIUS
    from lit_attention.sim.scenes import get_scene

    torch.manual_seed(0)
    policy = RecurrentBaseline(input="crop") if sequences else HardAttentionPolicy()
    module_class = SequenceDataModule if sequences else DemonstrationDataModule
    datamodule = module_class(root=str(tiny_dataset))
    datamodule.use(policy.data_request())
    datamodule.setup("validate")
    dataset = open_dataset(tiny_dataset)
    camera = torch.tensor(dataset.arrays[keys.CAMERA_POSE][:, :3])
    near = (camera - torch.as_tensor(get_scene(dataset.scene).target_point())).norm(dim=1)
    near = near <= SLOWDOWN_RADIUS
    rows = frames_of(datamodule, "val")
    assert torch.equal(datamodule.split("val").tensors[keys.NEAR_TARGET], near[rows])
    count = int(near[rows].sum())
    assert 0 < count < len(rows)  # the tiny validation split has both kinds of frame
    metrics = _validated(policy, datamodule)
    weighted = count * metrics["val/mse_near"] + (len(rows) - count) * metrics["val/mse_far"]
    assert weighted / len(rows) == pytest.approx(metrics["val/loss"], rel=1e-4)
    assert metrics["val/mse_near"] != pytest.approx(metrics["val/mse_far"], rel=1e-2)
