"""MetaSTN: the second-order meta step, its splits and epochs, training and rollouts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from datamodules.meta import MetaDataModule
from lit_attention import keys
from lit_attention.cli import main
from lit_attention.models.dsae import DeepSpatialAutoencoder
from lit_attention.models.meta_stn import MetaSTNPolicy, RetrainedSTNPolicy
from lit_attention.nn.backbone import count_parameters
from lit_attention.nn.dsae import keypoint_pixels
from lit_attention.nn.meta import adapted_parameters, meta_loss
from lit_attention.nn.stn import AttentionTransformer
from tests.conftest import synthetic_batch
from tests.tiny import ROOT, logged_events, tiny_override

INNER_LR = 0.5


def _tiny_problem():
    torch.manual_seed(0)
    locate = nn.Sequential(nn.Flatten(), nn.Linear(2 * 6 * 8, 2), nn.Tanh()).double()
    controller = nn.Sequential(nn.Flatten(), nn.Linear(2 * 3 * 4, 3)).double()
    transformer = AttentionTransformer(4, 3, "bilinear")

    def crop(images, centres):
        return transformer(images, centres, 0.5)

    batches = [
        (torch.randn(5, 2, 6, 8, dtype=torch.float64), torch.randn(5, 3, dtype=torch.float64))
        for _ in range(2)
    ]
    return locate, controller, crop, batches


def _finite_difference(loss_of, parameters, eps=1e-6) -> list[torch.Tensor]:
    estimates = []
    for p in parameters:
        estimate = torch.zeros_like(p)
        flat = p.data.view(-1)  # moved in place; the loss itself needs autograd
        for i in range(p.numel()):
            flat[i] += eps
            up = loss_of().item()
            flat[i] -= 2 * eps
            down = loss_of().item()
            flat[i] += eps
            estimate.view(-1)[i] = (up - down) / (2 * eps)
        estimates.append(estimate)
    return estimates


def test_the_meta_gradient_matches_finite_differences_and_needs_the_second_order_term():
    locate, controller, crop, (train, val) = _tiny_problem()

    def loss_of():
        return meta_loss(controller, locate, crop, train, val, INNER_LR)

    parameters = list(locate.parameters())
    analytic = torch.autograd.grad(loss_of(), parameters)
    numeric = _finite_difference(loss_of, parameters)
    for a, n in zip(analytic, numeric, strict=True):
        assert torch.allclose(a, n, atol=1e-7, rtol=1e-5)

    def first_order_loss():  # the adapted weights cut off from the localisation network
        windows = crop(train[0], locate(train[0]))
        inner = nn.functional.mse_loss(controller(windows), train[1])
        adapted = {
            k: v.detach() for k, v in adapted_parameters(controller, inner, INNER_LR).items()
        }
        val_windows = crop(val[0], locate(val[0]))
        return nn.functional.mse_loss(
            torch.func.functional_call(controller, adapted, (val_windows,)), val[1]
        )

    first_order = torch.autograd.grad(first_order_loss(), parameters)
    assert not torch.allclose(first_order[0], analytic[0], atol=1e-7, rtol=1e-5)


def test_the_inner_step_leaves_the_controller_unchanged():
    locate, controller, crop, (train, val) = _tiny_problem()
    before = {k: v.clone() for k, v in controller.state_dict().items()}
    meta_loss(controller, locate, crop, train, val, INNER_LR).backward()
    assert all(torch.equal(before[k], v) for k, v in controller.state_dict().items())
    assert all(p.grad is not None for p in locate.parameters())


def test_meta_splits_are_in_order_and_refuse_bad_fractions(tiny_dataset):
    datamodule = MetaDataModule(root=str(tiny_dataset))
    assert datamodule.demo_splits(10) == {
        "train": range(0, 4), "meta": range(4, 8), "val": range(8, 9), "test": range(9, 10)
    }  # fmt: skip
    assert "test" not in MetaDataModule(root=str(tiny_dataset), split=(0.6, 0.3, 0.1)).demo_splits(
        10
    )
    with pytest.raises(
        ValueError, match=r"split must be three positive fractions .* got \[0.6, 0.6, 0.1\]"
    ):
        MetaDataModule(root=str(tiny_dataset), split=(0.6, 0.6, 0.1))
    with pytest.raises(ValueError, match="too small for the split"):
        datamodule.demo_splits(2)


def test_an_epoch_is_a_plain_pass_then_meta_pairs(tiny_dataset):
    policy = MetaSTNPolicy()
    datamodule = MetaDataModule(root=str(tiny_dataset), batch_size=16)
    datamodule.use(policy.data_request())
    datamodule.setup("fit")
    epoch = list(datamodule.train_dataloader())
    plain = [train for train, meta in epoch if meta is None]
    assert len(epoch) == len(datamodule.train_dataloader()) and 0 < len(plain) < len(epoch)
    assert all(meta is None for _, meta in epoch[: len(plain)])  # the plain pass comes first
    assert epoch[-1][1][keys.INPUT].shape[1:] == (5, 96, 128)


def _assert_rolled_out(run: Path, policy: str) -> None:
    """The fit rolled out its best checkpoint on every test trajectory, the window drawn."""
    result = json.loads((run / "result.json").read_text())
    assert result["policy"] == f"lit_attention.models.meta_stn.{policy}"
    assert len(result["episodes"]) == 3
    assert "val_rollout/animation" in logged_events(run).Tags()["images"]


def test_meta_stn_trains_rolls_out_with_its_window_and_retrains_end_to_end(tiny_dataset, tmp_path):
    override = tiny_override(tiny_dataset, tmp_path)
    args = ["fit", "--config", str(ROOT / "configs/meta_stn.yaml"), "--config", str(override),
            "--trainer.max_epochs", "1", "--model.sampler", "linearised"]  # fmt: skip
    assert main(args) == 0
    (run,) = (tmp_path / "runs" / "meta_stn").iterdir()
    logged = set(logged_events(run).Tags()["scalars"])
    assert {"train/plain_loss", "train/meta_loss", "val/window_target_distance_px"} <= logged
    (checkpoint,) = (run / "checkpoints").glob("best-*.ckpt")
    _assert_rolled_out(run, "MetaSTNPolicy")
    policy = MetaSTNPolicy.load_policy(checkpoint)
    assert not torch.equal(  # the meta step moved the localisation network off the centre
        policy.net.locate.regressor[-1].weight,
        torch.zeros_like(policy.net.locate.regressor[-1].weight),
    )
    observation = {
        keys.IMAGE: np.zeros((48, 64, 3), np.uint8),
        keys.TARGET_PIXEL: np.full(2, np.nan),  # read by nothing: no privileged input
        keys.RELATIVE_POSE: np.zeros(6),
    }
    x0, y0, x1, y1 = policy.window(observation)
    assert (x1 - x0, y1 - y0) == pytest.approx((32, 24))  # half the 64x48 frame

    retrain = ["fit", "--config", str(ROOT / "configs/meta_stn_retrained.yaml"),
               "--config", str(override), "--model.stn_checkpoint", str(checkpoint),
               "--trainer.max_epochs", "1"]  # fmt: skip
    assert main(retrain) == 0
    (run,) = (tmp_path / "runs" / "meta_stn_retrained").iterdir()
    loaded = RetrainedSTNPolicy(stn_checkpoint=str(checkpoint))  # the MetaSTN comes in eval
    loaded.on_fit_start()  # as the fit begins: every part trains, batch norm included
    assert all(module.training for module in loaded.modules())
    _assert_rolled_out(run, "RetrainedSTNPolicy")
    retrained = RetrainedSTNPolicy.load_policy(next((run / "checkpoints").glob("best-*.ckpt")))
    moved = retrained.net.locate.regressor[-1].weight != policy.net.locate.regressor[-1].weight
    assert moved.any()  # end to end: the localisation network trained too
    assert retrained.window(observation) == pytest.approx(
        retrained.net.box(retrained._observation_batch(observation)[keys.INPUT], (64, 48)).numpy()
    )


def test_bad_meta_stn_arguments_are_refused(tiny_dsae):
    with pytest.raises(ValueError, match="unknown localisation 'keypoints'; choose from"):
        MetaSTNPolicy(localisation="keypoints")
    with pytest.raises(ValueError, match="localisation: dsae needs model.dsae_checkpoint"):
        MetaSTNPolicy(localisation="dsae")
    with pytest.raises(ValueError, match="scale must be in"):
        MetaSTNPolicy(scale=0.05)
    assert (
        MetaSTNPolicy(
            localisation="dsae", dsae_checkpoint=str(tiny_dsae)
        ).net.locate.encoder.keypoints
        == 4
    )


def test_guided_initialisation_then_annealed_meta_steps(tiny_dsae, tiny_dataset, tmp_path):
    override = tiny_override(tiny_dataset, tmp_path, every_n_epochs=100)
    args = ["fit", "--config", str(ROOT / "configs/meta_stn.yaml"), "--config", str(override),
            "--model.localisation", "dsae", "--model.dsae_checkpoint", str(tiny_dsae),
            "--model.guide_keypoint", "1", "--model.guide_epochs", "1", "--model.anneal", "true",
            "--trainer.max_epochs", "2"]  # fmt: skip
    assert main(args) == 0
    (run,) = (tmp_path / "runs" / "meta_stn").iterdir()
    policy = MetaSTNPolicy.load_policy(run / "checkpoints" / "last.ckpt")
    assert float(policy.net.current_scale) == pytest.approx(math.exp(-0.02))  # epoch 1
    # The plateau schedulers stepped once, after the guided epoch, on epoch 1's val/loss.
    schedulers = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)["lr_schedulers"]
    (epoch_1_loss,) = [e.value for e in logged_events(run).Scalars("val/loss") if e.step > 0][-1:]
    for scheduler in schedulers:
        assert scheduler["last_epoch"] == 1
        assert scheduler["best"] == pytest.approx(epoch_1_loss, rel=1e-5)
    images = synthetic_batch(policy)[keys.INPUT]
    with torch.no_grad():
        pixels = keypoint_pixels(policy.net.locate.encoder(images[:, :3]), 128, 96)[:, 1]
    assert torch.allclose(policy.guide_targets(images), pixels / torch.tensor([64, 48]) - 1)
    encoder = policy.train().net.locate.encoder  # as during the fit: the same targets
    statistics = {name: value.clone() for name, value in encoder.state_dict().items()}
    assert torch.allclose(policy.guide_targets(images), pixels / torch.tensor([64, 48]) - 1)
    assert encoder.training and all(
        torch.equal(value, encoder.state_dict()[name]) for name, value in statistics.items()
    )  # batch norm's running statistics untouched
    fresh = MetaSTNPolicy(localisation="dsae", dsae_checkpoint=str(tiny_dsae))
    fresh.on_fit_start()  # the loaded encoder is fine-tuned in train mode, as the rest
    assert all(module.training for module in fresh.modules())
    with pytest.raises(ValueError, match="guide_keypoint 7 is not a keypoint of the DSAE"):
        MetaSTNPolicy(localisation="dsae", dsae_checkpoint=str(tiny_dsae), guide_keypoint=7)
    with pytest.raises(ValueError, match="guide_keypoint needs localisation: dsae"):
        MetaSTNPolicy(guide_keypoint=1)


def test_parameter_counts_match_thesis_table_9_6(tmp_path):
    dsae = DeepSpatialAutoencoder(keypoints=64)
    path = tmp_path / "dsae64.ckpt"
    torch.save({"hyper_parameters": dict(dsae.hparams), "state_dict": dsae.state_dict()}, path)
    expected = {  # thesis table 9.6: 279K, 256K, 1.226M, 1.204M
        (0.5, "cnn"): 279, (0.25, "cnn"): 256, (0.5, "dsae"): 1226, (0.25, "dsae"): 1204,
    }  # fmt: skip
    for (scale, localisation), thousands in expected.items():
        checkpoint = str(path) if localisation == "dsae" else None
        policy = MetaSTNPolicy(scale=scale, localisation=localisation, dsae_checkpoint=checkpoint)
        assert round(count_parameters(policy.net) / 1000) == thousands


@pytest.mark.parametrize(
    "variant", sorted((ROOT / "configs/meta").glob("*.yaml")), ids=lambda p: p.stem
)
def test_every_table_8_1_variant_runs_after_meta_stn(variant, tiny_dataset, tiny_dsae, tmp_path):
    override = tiny_override(tiny_dataset, tmp_path)
    args = ["fit", "--config", str(ROOT / "configs/meta_stn.yaml"), "--config", str(variant),
            "--config", str(override), "--trainer.fast_dev_run", "1"]  # fmt: skip
    if "dsae_checkpoint" in variant.read_text():
        args += ["--model.dsae_checkpoint", str(tiny_dsae)]
    assert main(args) == 0
