"""Spatial features: the soft-argmax, the DSAE's parts and losses, whole-demonstration batches."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from datamodules.demonstrations import DemonstrationDataModule
from datamodules.samplers import ConsecutiveFrames, DemoBatchSampler
from lit_attention import keys
from lit_attention.cli import main
from lit_attention.data.cache import open_dataset
from lit_attention.models.dsae import (
    DeepSpatialAutoencoder,
    KeypointDistance,
    grayscale_target,
    own_frames,
    slowness,
)
from lit_attention.models.heuristic_crop import HeuristicCropPolicy
from lit_attention.models.keypoints import KeypointPolicy
from lit_attention.nn.backbone import count_parameters
from lit_attention.nn.dsae import (
    DSAEDecoder,
    DSAEEncoder,
    SpatialSoftArgmax,
    keypoint_pixels,
    map_size,
)
from lit_attention.nn.frozen import load_dsae_encoder
from lit_attention.preprocess import DataRequest, InputSpec, network_inputs
from tests.tiny import ROOT, logged_events, tiny_override


def test_soft_argmax_finds_a_peak_in_unit_coordinates():
    maps = torch.zeros(1, 2, 5, 9)
    maps[0, 0, 0, 0] = 100.0  # top-left
    maps[0, 1, 4, 8] = 100.0  # bottom-right
    points = SpatialSoftArgmax()(maps)
    assert torch.allclose(points, torch.tensor([[[-1.0, -1.0], [1.0, 1.0]]]), atol=1e-4)


def test_soft_argmax_stays_fp32_under_bf16_and_learns_its_temperature():
    softargmax = SpatialSoftArgmax()
    maps = torch.randn(2, 3, 7, 11, requires_grad=True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        points = softargmax(maps.bfloat16())
    assert points.dtype == torch.float32
    assert torch.allclose(points, softargmax(maps), atol=0.05)
    points.sum().backward()
    assert softargmax.temperature.grad is not None and maps.grad is not None


def test_dsae_encoder_matches_the_original_architecture():
    encoder = DSAEEncoder(64)
    assert count_parameters(encoder) == 1_062_977  # 256, 128, 64 channels + the temperature
    assert encoder.feature_maps(torch.zeros(2, 3, 96, 128)).shape == (2, 64, 37, 53)
    assert (map_size(128), map_size(96)) == (53, 37)
    latent = encoder(torch.zeros(2, 3, 96, 128))
    assert latent.shape == (2, 128) and latent.abs().max() <= 1
    assert DSAEDecoder(128)(latent).shape == (2, 1, 24, 32)


def test_keypoints_map_to_the_receptive_field_centres():
    corners = keypoint_pixels(torch.tensor([[-1.0, -1.0, 1.0, 1.0]]), 128, 96)
    assert corners.tolist() == [[[11.5, 11.5], [115.5, 83.5]]]


def _frames(demo_lengths: list[int]) -> ConsecutiveFrames:
    demo_index = torch.cat([torch.full((n,), d) for d, n in enumerate(demo_lengths)])
    return ConsecutiveFrames({keys.DEMO_INDEX: demo_index, "row": torch.arange(len(demo_index))})


def _g_slow(batch: dict[str, torch.Tensor], track: torch.Tensor) -> torch.Tensor:
    """g_slow of a batch's own frames for keypoints ``track[row]``."""
    values = slowness(track[batch["row"]], batch[keys.PREVIOUS_FRAME], batch[keys.NEXT_FRAME])
    return values[own_frames(batch)].sum()


def test_g_slow_costs_only_the_ends_of_a_linear_track_and_never_joins_demos():
    steps = torch.arange(6, dtype=torch.float32)[:, None]
    track = torch.cat([steps * 0.1, steps * -0.2], dim=1)  # constant velocity (0.1, -0.2)
    one_demo = _frames([6])[list(range(6))]
    assert _g_slow(one_demo, track).item() == pytest.approx(2 * (0.1**2 + 0.2**2))
    two_demos = _frames([6, 6])[list(range(12))]  # a jump between demos is not an acceleration
    assert _g_slow(two_demos, torch.cat([track, track + 5.0])).item() == pytest.approx(
        4 * (0.1**2 + 0.2**2)
    )


def test_neighbour_positions_mark_run_context_and_demo_boundaries():
    frames = _frames([5, 3])
    batch = frames[[1, 2, 3, 5, 6, 7, 0]]  # a run of demo 0 with context, demo 1, a lone frame
    assert batch[keys.PREVIOUS_FRAME].tolist() == [-1, 0, 1, 3, 3, 4, 6]
    assert batch[keys.NEXT_FRAME].tolist() == [1, 2, -1, 4, 5, 5, -1]
    assert own_frames(batch).tolist() == [False, True, False, True, True, True, False]


@pytest.mark.parametrize("run_length", [1, 3, 8])
def test_runs_give_every_frame_its_loss_once_an_epoch(run_length):
    lengths = [5, 3, 7, 2, 9, 4]
    frames = _frames(lengths)
    sampler = DemoBatchSampler(frames.tensors[keys.DEMO_INDEX], 8, True, run_length)
    track = torch.randn(sum(lengths), 4)
    whole = _g_slow(frames[list(range(sum(lengths)))], track)
    for _ in range(3):  # new orders, the same number of batches
        batches = [frames[indices] for indices in sampler]
        assert len(batches) == len(sampler) == sum(lengths) // 8
        own_rows = torch.cat([batch["row"][own_frames(batch)] for batch in batches])
        assert sorted(own_rows.tolist()) == list(range(sum(lengths)))  # each once
        assert sum(_g_slow(batch, track) for batch in batches).item() == pytest.approx(
            whole.item(), rel=1e-5
        )
    with pytest.raises(ValueError, match="run_length must be in 1..batch_size=8, got 9"):
        DemoBatchSampler(frames.tensors[keys.DEMO_INDEX], 8, True, 9)


def test_keypoint_distances_and_spreads_skip_frames_without_a_target():
    metric = KeypointDistance(2)
    target = torch.tensor([[10.0, 10.0], [13.0, 14.0], [float("nan"), 0.0]])
    still = torch.full((3, 1, 2), 50.0)
    metric.update(torch.cat([target[:, None].nan_to_num(99.0), still], dim=1), target)
    assert torch.allclose(
        metric.compute().float(),
        torch.tensor([0.0, (2 * 40**2) ** 0.5 / 2 + (37**2 + 36**2) ** 0.5 / 2]),
    )
    spreads, target_spread = metric.spreads()
    assert torch.allclose(spreads.float(), torch.tensor([2.5, 0.0]))  # the tracker moves, 5 px
    assert torch.isclose(target_spread.float(), torch.tensor(2.5))  # over two frames: +/-2.5


def test_grayscale_target_is_an_area_average():
    images = torch.full((1, 3, 96, 128), 0.5)
    target = grayscale_target(images)
    assert target.shape == (1, 1, 24, 32) and torch.allclose(target, torch.full_like(target, 0.5))


def test_demo_batches_hold_whole_demos_in_order():
    demo_index = torch.tensor([0] * 5 + [1] * 3 + [2] * 7 + [3] * 2)
    sampler = DemoBatchSampler(demo_index, batch_size=8, shuffle=True)
    batches = list(sampler)
    assert len(batches) == len(sampler) == 3
    assert sorted(i for b in batches for i in b) == list(range(17))
    for batch in batches:
        assert batch == sorted(batch)  # frames in order
        demos = demo_index[batch].unique()
        assert sum((demo_index == d).sum().item() for d in demos) == len(batch)  # whole demos


def test_run_batches_mix_demos_and_train_a_dsae(tiny_dataset):
    model = DeepSpatialAutoencoder(keypoints=8)
    datamodule = DemonstrationDataModule(
        root=str(tiny_dataset), batch_size=16, batch_by_demo=True, run_length=4
    )
    datamodule.use(model.data_request())
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    own = own_frames(batch)
    assert 16 <= own.sum() < 20 and len(own) > own.sum()  # about a batch, plus context
    assert len(batch[keys.DEMO_INDEX][own].unique()) > 1  # frames of several demonstrations
    losses, _ = model.losses(batch)
    assert all(torch.isfinite(value) for value in losses.values())
    with pytest.raises(ValueError, match="run_length 4 needs batch_by_demo: true"):
        DemonstrationDataModule(root=str(tiny_dataset), run_length=4)


def test_dsae_batches_carry_demo_index_and_input_pixels(tiny_dataset):
    model = DeepSpatialAutoencoder(keypoints=8)
    datamodule = DemonstrationDataModule(root=str(tiny_dataset), batch_size=64, batch_by_demo=True)
    datamodule.use(model.data_request())
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    assert batch[keys.INPUT].shape[1:] == (3, 96, 128)
    assert keys.DEMO_INDEX in batch and batch[keys.TARGET_PIXEL].shape[1] == 2
    stored = torch.from_numpy(datamodule.dataset.arrays[keys.TARGET_PIXEL][:40])
    train = datamodule.split("train").tensors[keys.TARGET_PIXEL][:40]  # rows in dataset order
    assert torch.allclose(train, 2 * stored)  # 64x48 frames, pixels of the 128x96 input
    losses, _ = model.losses(batch)
    assert set(losses) == {"loss", "reconstruction", "slow", "action"}
    optimiser = model.configure_optimizers()
    first = losses["loss"]
    for _ in range(5):
        optimiser.zero_grad()
        loss = model.losses(batch)[0]["loss"]
        loss.backward()
        optimiser.step()
    assert model.losses(batch)[0]["loss"] < first


def test_bad_dsae_weights_are_refused():
    with pytest.raises(ValueError, match="not all zero"):
        DeepSpatialAutoencoder(reconstruction_weight=0, slow_weight=0, action_weight=0)
    with pytest.raises(ValueError, match="temperature must be positive, got 0"):
        DeepSpatialAutoencoder(temperature=0)


def test_a_lower_start_temperature_sharpens_the_softmax():
    maps = torch.zeros(1, 1, 5, 5)
    maps[0, 0, 4, 4] = 1.0  # one weakly brighter location
    faithful = DeepSpatialAutoencoder(keypoints=1).encoder.softargmax(maps)
    sharp = DeepSpatialAutoencoder(keypoints=1, temperature=0.1).encoder.softargmax(maps)
    assert sharp[0, 0, 0] > 0.99 > 0.2 > faithful[0, 0, 0] > 0  # pulled to x = 1 only when sharp


def test_the_dsae_trains_through_the_cli(tiny_dataset, tmp_path, capsys):
    override = tiny_override(tiny_dataset, tmp_path)
    small = tmp_path / "small.yaml"
    small.write_text(
        "model:\n  init_args:\n    keypoints: 8\ndata:\n  init_args:\n    batch_by_demo: true\n"
        "trainer:\n  callbacks:\n    - class_path: lightning.pytorch.callbacks.ModelCheckpoint\n"
        "      init_args:\n        monitor: val/loss\n"
        "    - class_path: lightning.pytorch.callbacks.ModelCheckpoint\n"
        "      init_args:\n        filename: last\n"
        "    - class_path: callbacks.keypoints.KeypointTracks\n"
    )
    args = ["fit", "--config", str(ROOT / "configs/dsae.yaml"), "--config", str(override),
            "--config", str(small), "--trainer.max_epochs", "1"]  # fmt: skip
    assert main(args) == 0
    (run,) = (tmp_path / "runs" / "dsae").iterdir()
    events = logged_events(run)
    tags = set(events.Tags()["scalars"])
    assert {"train/slow", "val/action", "val/keypoint_min_distance_px"} <= tags
    assert list((run / "checkpoints").glob("last.ckpt"))
    assert "val/keypoint_tracks" in events.Tags()["images"]
    assert (run / "keypoints" / "epoch_0000.png").is_file()
    (best,) = (run / "checkpoints").glob("epoch=*.ckpt")  # the monitored checkpoint
    summary = re.search(rf"best checkpoint {re.escape(str(best))}; (.*)", capsys.readouterr().out)
    assert summary and "val/keypoint_min_distance_px" in summary[1] and "val/loss" in summary[1]
    result = json.loads((run / "result.json").read_text())  # what `report` makes table 6.1 of
    assert result["checkpoint"] == str(best) and result["training"]["train_fraction"] == 0.8
    assert set(result["figures"]) == {"val/keypoint_min_distance_px", "val/loss"}


# --- the keypoint controller ---------------------------------------------------------------
def test_a_dsae_checkpoint_of_another_size_is_refused(tiny_dsae, tmp_path):
    with pytest.raises(ValueError, match="has 4 keypoints, the config says 64"):
        load_dsae_encoder(tiny_dsae, keypoints=64)
    other = tmp_path / "other.ckpt"
    torch.save({"hyper_parameters": {}, "state_dict": {}}, other)
    with pytest.raises(ValueError, match="is not a DeepSpatialAutoencoder checkpoint"):
        load_dsae_encoder(other)


def test_keypoint_features_are_cached_per_dsae_and_match_act(tiny_dsae, tiny_dataset):
    policy = KeypointPolicy(str(tiny_dsae))
    policy.on_fit_start()  # the controller trains, the frozen DSAE keeps its statistics
    frozen = {name for name, _ in policy.named_modules() if name.startswith("encoder")}
    assert frozen == {name for name, module in policy.named_modules() if not module.training}
    policy.eval()
    datamodule = DemonstrationDataModule(root=str(tiny_dataset))
    datamodule.use(policy.data_request())
    datamodule.setup("fit")
    features = datamodule.split("train").tensors[keys.INPUT]
    assert features.shape[1] == 8  # 4 keypoints
    cache = tiny_dataset / "features" / f"{policy.feature_key}.npy"
    assert cache.is_file()

    def must_not_run(images):
        raise AssertionError("the cached features should have been used")

    again = DemonstrationDataModule(root=str(tiny_dataset))
    again.use(DataRequest(policy.input_spec, None, must_not_run, policy.feature_key))
    again.setup("fit")
    assert torch.equal(again.split("train").tensors[keys.INPUT], features)
    # act on a raw cached frame gives what training sees for it
    dataset = datamodule.dataset
    obs = {key: np.asarray(dataset.arrays[key][3]) for key in
           (keys.IMAGE, keys.TARGET_PIXEL, keys.RELATIVE_POSE)}  # fmt: skip
    with torch.no_grad():
        expected = policy.head(features[3:4])[0].double().numpy()
    assert np.allclose(policy.act(obs), expected, atol=1e-5)
    cache.write_bytes(cache.read_bytes()[:40])  # cut short, as a disk gone full would leave it
    again = DemonstrationDataModule(root=str(tiny_dataset))
    again.use(policy.data_request())
    again.setup("fit")  # computed again, not a crash
    assert torch.equal(again.split("train").tensors[keys.INPUT], features)
    assert [p.name for p in cache.parent.iterdir()] == [cache.name]  # no temporary file left
    shutil.rmtree(tiny_dataset / "features")


def test_another_dsaes_weights_get_other_cached_features(tiny_dsae, tmp_path):
    checkpoint = torch.load(tiny_dsae, weights_only=True)
    first_weight = next(k for k, v in checkpoint["state_dict"].items() if v.is_floating_point())
    checkpoint["state_dict"][first_weight] = checkpoint["state_dict"][first_weight] + 0.01
    other = tmp_path / "other.ckpt"
    torch.save(checkpoint, other)
    assert KeypointPolicy(str(other)).feature_key != KeypointPolicy(str(tiny_dsae)).feature_key
    copy = tmp_path / "copy.ckpt"
    shutil.copy(tiny_dsae, copy)  # the same weights elsewhere: the same cache
    assert KeypointPolicy(str(copy)).feature_key == KeypointPolicy(str(tiny_dsae)).feature_key


def test_the_keypoint_controller_trains_and_rolls_out(tiny_dsae, tiny_dataset, tmp_path):
    override = tiny_override(tiny_dataset, tmp_path)
    args = ["fit", "--config", str(ROOT / "configs/keypoint_controller.yaml"),
            "--config", str(override), "--model.dsae_checkpoint", str(tiny_dsae),
            "--trainer.max_epochs", "1"]  # fmt: skip
    assert main(args) == 0
    (run,) = (tmp_path / "runs" / "keypoint_controller").iterdir()
    result = json.loads((run / "result.json").read_text())
    assert result["policy"] == "lit_attention.models.keypoints.KeypointPolicy"
    assert len(result["episodes"]) == result["episodes_count"] == 3  # every test trajectory
    losses = [e.value for e in logged_events(run).Scalars("train/loss")]
    assert losses and all(np.isfinite(losses))
    shutil.rmtree(tiny_dataset / "features")


def test_the_heuristic_crop_follows_a_keypoint_not_the_target(tiny_dsae, tiny_dataset):
    from lit_attention.eval.snapshots import ModuleSnapshot

    policy = HeuristicCropPolicy(str(tiny_dsae), feature_index=2).eval()
    dataset = open_dataset(tiny_dataset)
    images = np.asarray(dataset.arrays[keys.IMAGE][:6])
    centres = policy.window_centres(images, np.full((6, 2), np.nan))
    with torch.no_grad():
        inputs = network_inputs(images, centres, np.zeros((6, 6)), InputSpec("full", 128, 96))
        expected = policy.locator(torch.from_numpy(inputs[keys.INPUT]))
    pixels = keypoint_pixels(expected, 128, 96)[:, 2].double().numpy() / 2  # 64x48 frames
    assert np.allclose(centres, pixels, atol=1e-4)
    rebuilt = ModuleSnapshot.of(policy).build()  # workers rebuild it from its hparams
    assert rebuilt.feature_index == 2 and rebuilt.input_spec == policy.input_spec
    with pytest.raises(ValueError, match="feature_index 9 is not a keypoint of the DSAE"):
        HeuristicCropPolicy(str(tiny_dsae), feature_index=9)


def test_a_checkpoint_naming_the_heuristic_crops_former_module_still_loads(tiny_dsae, tmp_path):
    from lit_attention.models.base import POLICY_CLASS_KEY, BasePolicy

    policy = HeuristicCropPolicy(str(tiny_dsae), feature_index=2)
    path = tmp_path / "heuristic.ckpt"
    former = "lit_attention.models.keypoints.HeuristicCropPolicy"
    torch.save({"hyper_parameters": dict(policy.hparams), "state_dict": policy.state_dict(),
                POLICY_CLASS_KEY: former}, path)  # fmt: skip
    for loader in (BasePolicy, HeuristicCropPolicy):
        loaded = loader.load_policy(path)
        assert type(loaded) is HeuristicCropPolicy and loaded.feature_index == 2
    from lit_attention.policy import import_class

    assert import_class(former) is HeuristicCropPolicy  # what LightningCLI's _class_path names


def test_keypoint_bands_scores_each_distance_band(tiny_dataset, tiny_dsae):
    result = subprocess.run(
        [sys.executable, "docs/keypoint_bands.py", "--ckpt", str(tiny_dsae), "--data",
         str(tiny_dataset), "--json"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    table = json.loads(result.stdout.splitlines()[-1])
    assert sum(table["frames"]) > 0 and len(table["keypoints"]) == 3
    for row in table["keypoints"].values():
        banded = [v for v in row["by_band"] if v is not None]
        assert banded and min(banded) <= row["mean"] <= max(banded)  # the bands' weighted mean
    assert all(
        closest is None or closest <= min(r["by_band"][i] for r in table["keypoints"].values())
        for i, closest in enumerate(table["closest_any"])
    )  # frame by frame, the closest of every keypoint is at least as close as any one


@pytest.mark.parametrize(("demos", "added"), [(11, 0), (12, 0), (16, 0), (150, 0), (150, 40)])
def test_the_keypoint_tracks_draw_the_first_validation_demonstration_by_default(
    demos, added, monkeypatch
):
    import callbacks.keypoints as module
    from lit_attention.data.splits import split_demos

    class Dataset:  # demonstration d holds frames of value d; DAgger's ``added`` follow
        base_demos = demos
        arrays = {
            keys.IMAGE: np.repeat(np.arange(demos + added), 2),
            keys.TARGET_PIXEL: np.zeros(2 * (demos + added)),
        }

        def demo_slices(self):
            return [slice(2 * d, 2 * d + 2) for d in range(demos + added)]

    monkeypatch.setattr(module, "open_dataset", lambda root, verify: Dataset())
    monkeypatch.setattr(module, "run_folder", lambda trainer: "unused")
    tracks = module.KeypointTracks(data_root="unused")
    tracks.setup(None, None, "fit")
    (drawn,) = set(tracks.frames.tolist())
    assert drawn == split_demos(demos, 0.8)[1].start  # 9 of 11, not training demo 8
