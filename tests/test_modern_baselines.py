"""Today's default visual BC encoder (ResNet-18 + spatial softmax) and DrQ's random shift."""

from __future__ import annotations

import pytest
import torch

from datamodules.augment import AugmentedLoader, random_shift
from datamodules.demonstrations import DemonstrationDataModule
from lit_attention import keys
from lit_attention.cli import main
from lit_attention.models.baselines import ResNetSpatialSoftmaxPolicy
from lit_attention.nn.backbone import count_parameters
from tests.tiny import ROOT, tiny_config


def test_the_resnet_baseline_is_resnet18_with_a_spatial_softmax():
    policy = ResNetSpatialSoftmaxPolicy(128, 96, coord=True)
    images = torch.rand(2, 5, 96, 128) * 2 - 1
    assert policy({keys.INPUT: images}).shape == (2, 6)
    points = policy.net.keypoints(images)
    assert points.shape == (2, 32, 2) and points.abs().max() <= 1.0
    trunk = count_parameters(policy.net.trunk)
    assert 11.1e6 < trunk < 11.3e6  # ResNet-18 without its classifier: 11.2M
    with pytest.raises(ValueError, match="reads 128x96 images .* got 32x24"):
        ResNetSpatialSoftmaxPolicy(32, 24)  # its last map would be 1x1: no keypoint moves


def test_a_shift_moves_the_colour_channels_only_by_at_most_the_pad():
    images = torch.arange(2 * 5 * 12 * 16, dtype=torch.float32).reshape(2, 5, 12, 16)
    shifted = random_shift(images, 2, torch.Generator().manual_seed(0))
    assert torch.equal(shifted[:, 3:], images[:, 3:])  # CoordConv's maps stay put
    again = random_shift(images, 2, torch.Generator().manual_seed(0))
    assert torch.equal(shifted, again)  # seeded
    padded = torch.nn.functional.pad(images[:, :3], (2, 2, 2, 2), mode="replicate")
    for i in range(2):
        windows = [padded[i, :, y : y + 12, x : x + 16] for y in range(5) for x in range(5)]
        assert any(torch.equal(shifted[i, :3], w) for w in windows)
    sequences = images[:, None].expand(2, 3, 5, 12, 16)
    moved = random_shift(sequences, 2, torch.Generator().manual_seed(1))
    assert torch.equal(moved[:, 0], moved[:, 2])  # one shift per sequence


def test_augmentation_shifts_training_batches_only(tiny_dataset):
    datamodule = DemonstrationDataModule(root=str(tiny_dataset), augment="shift")
    datamodule.use(ResNetSpatialSoftmaxPolicy().data_request())
    datamodule.setup("fit")
    assert isinstance(datamodule.train_dataloader(), AugmentedLoader)
    shifted = next(iter(AugmentedLoader(datamodule.split_loader("train", False), 4, seed=0)))
    stored = next(iter(datamodule.split_loader("train", False)))
    assert shifted[keys.INPUT].shape == stored[keys.INPUT].shape
    assert not torch.equal(shifted[keys.INPUT], stored[keys.INPUT])
    assert torch.equal(shifted[keys.ACTION], stored[keys.ACTION])  # the labels untouched
    val = next(iter(datamodule.val_dataloader()))
    plain = next(iter(datamodule.split_loader("val", False)))
    assert torch.equal(val[keys.INPUT], plain[keys.INPUT])  # validation frames as stored


@pytest.mark.parametrize(
    ("args", "fragment"),
    [(["--data.augment", "flip"], "augment 'flip' is not one of none, shift"),
     (["--data.shift_pad", "0"], "shift_pad must be at least 1, got 0")],
)  # fmt: skip
def test_bad_augmentation_is_one_error_line(args, fragment, tiny_dataset, tmp_path, capsys):
    config = ROOT / "configs/attention_coord_32x24.yaml"
    assert main(["fit", *tiny_config(config, tiny_dataset, tmp_path), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and fragment in err[-1], err


def test_a_crop_family_trains_with_shifted_frames(tiny_dataset, tmp_path):
    config = ROOT / "configs/attention_coord_32x24.yaml"
    shift = ROOT / "configs/overrides/augment_shift.yaml"
    args = ["fit", *tiny_config(config, tiny_dataset, tmp_path), "--config", str(shift),
            "--trainer.fast_dev_run", "1"]  # fmt: skip
    assert main(args) == 0
