"""Networks, policies and the shared preprocessing path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from datamodules.demonstrations import DemonstrationDataModule
from lit_attention import keys
from lit_attention.data.cache import open_dataset
from lit_attention.data.generate import demo_spec
from lit_attention.data.splits import split_demos
from lit_attention.models.base import alignment_loss
from lit_attention.models.baselines import FullImagePolicy, RelativeBaseline
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.nn.backbone import count_parameters
from lit_attention.preprocess import InputSpec, centred_boxes, network_inputs, observation_inputs
from lit_attention.sim.env import ReachingEnv

from .conftest import TINY, synthetic_batch

# Thesis table 9.6, in thousands of parameters.
PARAMETER_COUNTS = [
    (lambda: RelativeBaseline(), 5),
    (lambda: FullImagePolicy(128, 96), 266),
    (lambda: FullImagePolicy(128, 96, coord=True), 269),
    (lambda: FullImagePolicy(64, 48), 147),
    (lambda: FullImagePolicy(64, 48, coord=True), 151),
    (lambda: FullImagePolicy(32, 24), 125),
    (lambda: FullImagePolicy(32, 24, coord=True), 128),
    (lambda: HardAttentionPolicy(64, 48, "v1"), 147),
    (lambda: HardAttentionPolicy(64, 48, "v2"), 146),
    (lambda: HardAttentionPolicy(64, 48, "tile"), 148),
    (lambda: HardAttentionPolicy(64, 48, "coord"), 151),
    (lambda: HardAttentionPolicy(32, 24, "v1"), 125),
    (lambda: HardAttentionPolicy(32, 24, "v2"), 125),
    (lambda: HardAttentionPolicy(32, 24, "tile"), 126),
    (lambda: HardAttentionPolicy(32, 24, "coord"), 128),
]

VARIANTS = [make for make, _ in PARAMETER_COUNTS] + [
    lambda level=level: HardAttentionPolicy(32, 24, "pe", pe_levels=level) for level in (1, 2, 5)
]


@pytest.mark.parametrize(("make", "thousands"), PARAMETER_COUNTS)
def test_parameter_counts_match_thesis_table(make, thousands):
    assert round(count_parameters(make()) / 1000) == thousands


@pytest.mark.parametrize("make", VARIANTS)
def test_forward_shapes_and_finite(make):
    policy = make()
    batch = synthetic_batch(policy)
    assert batch[keys.INPUT].shape[1:2] in ((6,), (policy.input_spec.channels,))
    out = policy(batch)
    assert out.shape == (4, 6) and torch.isfinite(out).all()


def test_positional_encoding_channel_counts():
    assert [
        HardAttentionPolicy(encoding="pe", pe_levels=n).input_spec.channels for n in (1, 2, 5)
    ] == [7, 11, 23]


def test_tiny_model_overfits_tiny_batch():
    torch.manual_seed(0)
    policy = HardAttentionPolicy(32, 24, "coord")
    batch = synthetic_batch(policy, batch=8)
    optimiser = torch.optim.Adam(policy.parameters(), lr=1e-3)
    first = None
    for _ in range(150):
        optimiser.zero_grad()
        loss = policy.compute_loss(batch)["loss"]
        loss.backward()
        optimiser.step()
        first = first if first is not None else loss.item()
    assert loss.item() < 0.05 * first


def test_alignment_loss_is_zero_for_aligned_actions_and_skips_zero_labels():
    target = torch.tensor([[1.0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 0]])
    assert alignment_loss(2 * target, target).item() == pytest.approx(0.0, abs=1e-2)
    opposite = alignment_loss(-target, target).item()
    assert opposite == pytest.approx(np.pi, abs=1e-2)


def test_window_boxes_are_centred_and_shifted_inside():
    boxes = centred_boxes(
        np.array([[64, 48], [2, 2], [127, 95], [np.nan, np.nan]]), (32, 24), (128, 96)
    )
    np.testing.assert_array_equal(boxes[0], [48, 36, 80, 60])
    np.testing.assert_array_equal(boxes[1], [0, 0, 32, 24])
    np.testing.assert_array_equal(boxes[2], [96, 72, 128, 96])
    np.testing.assert_array_equal(boxes[3], [48, 36, 80, 60])


def test_coord_crop_carries_global_coordinates():
    images = np.zeros((1, 96, 128, 3), np.uint8)
    inputs = network_inputs(images, np.array([[120.0, 10.0]]), np.zeros((1, 6)),
                            InputSpec("crop", 32, 24, coord=True))  # fmt: skip
    x_map, y_map = inputs[keys.INPUT][0, 3], inputs[keys.INPUT][0, 4]
    assert x_map[0, -1] == pytest.approx(1.0) and x_map[0, 0] > 0.4  # right edge of the image
    assert y_map[0, 0] == pytest.approx(-1.0)  # top edge of the image


@pytest.mark.parametrize(
    "make",
    [lambda: HardAttentionPolicy(32, 24, "tile"), lambda: FullImagePolicy(64, 48, True),
     lambda: RelativeBaseline()],
)  # fmt: skip
def test_datamodule_and_act_see_the_same_tensor(tiny_dataset, make):
    """The training tensor of a cached frame equals what `act` builds from a fresh render."""
    policy = make().eval()
    datamodule = DemonstrationDataModule(root=str(tiny_dataset), batch_size=4)
    datamodule.use(policy.data_request())
    datamodule.setup("fit")
    dataset = open_dataset(tiny_dataset)
    demo = split_demos(dataset.num_demos, 0.8)[0][1]  # a training demo
    sample = dataset.demo_slices()[demo].start + 5
    train_split = datamodule.split("train")
    row = sample - dataset.demo_slices()[split_demos(dataset.num_demos, 0.8)[0][0]].start
    cached = train_split[[row]]
    np.testing.assert_array_equal(
        cached[keys.ACTION][0].numpy(), dataset.arrays[keys.ACTION][sample]
    )

    with ReachingEnv(dataset.scene, TINY.intrinsics) as env:
        env.reset(demo_spec(TINY, demo)[0], render=False)
        pose = dataset.arrays[keys.CAMERA_POSE][sample].astype(np.float64)
        env.camera.teleport(pose[:3], pose[3:])
        obs = env.observe()
    np.testing.assert_array_equal(obs[keys.IMAGE], dataset.arrays[keys.IMAGE][sample])
    live = observation_inputs(obs, policy.input_spec)
    for key, value in live.items():
        np.testing.assert_allclose(value, cached[key].numpy(), atol=1e-5)
    with torch.no_grad():
        expected = policy({k: v for k, v in cached.items()})[0].numpy()
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-5)


def test_split_is_by_whole_demonstrations_in_order():
    train, val, test = split_demos(150, 0.8)
    assert (train, val, test) == (range(0, 120), range(120, 135), range(135, 150))
    assert split_demos(150, 0.1)[0] == range(0, 15)
    assert split_demos(150, 0.1)[1:] == (val, test)
    with pytest.raises(ValueError, match="train_fraction 0.9 must be in 0.05..0.8"):
        split_demos(150, 0.9)


def test_bad_model_arguments_are_one_line_errors():
    with pytest.raises(ValueError, match="unknown encoding 'foo'; choose one of v1, v2"):
        HardAttentionPolicy(encoding="foo")
    with pytest.raises(ValueError, match="crop window 200x24 does not fit the 128x96 image"):
        HardAttentionPolicy(window_width=200)
    with pytest.raises(ValueError, match="full-image size 100x50 is not one of"):
        FullImagePolicy(100, 50)


def test_every_model_is_a_policy():
    from lit_attention.policy import Policy

    assert all(isinstance(make(), Policy) for make in VARIANTS)
