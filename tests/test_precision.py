"""The precision policy: bf16 mixed precision agrees with fp32, trains, and leaves act() fp32."""

from __future__ import annotations

import lightning as L
import pytest
import torch

from datamodules.samplers import TensorDictDataset, batch_loader
from lit_attention.common import precision
from lit_attention.models.baselines import FullImagePolicy, RelativeBaseline
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.runs.training import cli_main

from .conftest import synthetic_batch

# bf16 keeps 8 mantissa bits (a relative rounding of 0.4%); through these networks the
# largest output differs from fp32 by 0.3-0.7% of the largest output, so allow 2%.
BF16_TOLERANCE = 0.02

FAMILIES = {
    "relative": lambda: RelativeBaseline(),
    "full_128x96": lambda: FullImagePolicy(128, 96),
    "full_32x24_coord": lambda: FullImagePolicy(32, 24, coord=True),
    **{
        f"attention_{encoding}_32x24": lambda encoding=encoding: HardAttentionPolicy(
            32, 24, encoding, pe_levels=2
        )
        for encoding in ("v1", "v2", "tile", "coord", "pe")
    },
    # one column wide after conv3, where torch's CPU bf16 convolution returns garbage
    "attention_coord_24x96": lambda: HardAttentionPolicy(24, 96, "coord"),
    "attention_tile_26x40": lambda: HardAttentionPolicy(26, 40, "tile"),
}


@pytest.mark.parametrize("make", FAMILIES.values(), ids=FAMILIES.keys())
def test_bf16_forward_agrees_with_fp32(make):
    torch.manual_seed(0)
    policy = make().eval()
    batch = synthetic_batch(policy, batch=8)
    with torch.no_grad():
        reference = policy(batch)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = policy(batch)
    assert low.dtype == torch.bfloat16
    error = (low.float() - reference).abs().max()
    assert error <= BF16_TOLERANCE * reference.abs().max()


@pytest.mark.parametrize("make", FAMILIES.values(), ids=FAMILIES.keys())
def test_one_bf16_lightning_step_lowers_the_loss(make):
    torch.manual_seed(0)
    policy = make()
    policy.lr = 1e-3  # one Adam step moves each weight by about lr
    batch = synthetic_batch(policy, batch=8)
    before = policy.compute_loss(batch)["loss"].item()
    trainer = L.Trainer(
        precision="bf16-mixed", max_steps=1, accelerator="cpu", logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
    )  # fmt: skip
    trainer.fit(policy, batch_loader(TensorDictDataset(batch), 8, shuffle=False))
    assert all(p.dtype == torch.float32 for p in policy.parameters())  # fp32 master weights
    state = trainer.optimizers[0].state
    assert all(s["exp_avg"].dtype == torch.float32 for s in state.values())
    policy.train()
    assert policy.compute_loss(batch)["loss"].item() < before


@pytest.mark.parametrize("width", range(19, 28))
def test_a_one_column_convolution_runs_in_fp32(width):
    from lit_attention.nn.backbone import ConvEncoder

    torch.manual_seed(0)
    encoder = ConvEncoder(5, width, 48).eval()
    assert encoder.fp32_layers == (False, False, width <= 26)
    images = torch.randn(16, 5, 48, width)
    with torch.no_grad():
        reference = encoder(images)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = encoder(images)
    assert torch.isfinite(low).all()
    assert (low.float() - reference).abs().max() <= BF16_TOLERANCE * reference.abs().max()


def test_losses_are_fp32_under_autocast():
    policy = HardAttentionPolicy(32, 24, "coord")
    with torch.autocast("cpu", dtype=torch.bfloat16):
        losses = policy.compute_loss(synthetic_batch(policy))
    assert losses["loss"].dtype == torch.float32


def test_act_stays_fp32_inside_an_autocast_region():
    torch.manual_seed(0)
    policy = FullImagePolicy(64, 48, coord=True).eval()
    batch = synthetic_batch(policy, batch=1)
    observation = {  # act() preprocesses a raw frame: rebuild one from the batch
        "image": ((batch["input"][0, :3].permute(1, 2, 0) + 1) * 127.5).round().byte().numpy(),
        "target_pixel": [64.0, 48.0],
        "relative_pose": [0.0] * 6,
    }
    expected = policy.act(observation)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert (policy.act(observation) == expected).all()


@pytest.mark.parametrize("make", [FullImagePolicy, HardAttentionPolicy])
def test_channels_last_computes_the_same_numbers(make):
    torch.manual_seed(0)
    last = make(channels_last=True).eval()
    plain = make(channels_last=False).eval()
    plain.load_state_dict(last.state_dict())
    assert last.net.encoder.conv1.weight.is_contiguous(memory_format=torch.channels_last)
    batch = synthetic_batch(last)
    with torch.no_grad():
        torch.testing.assert_close(last(batch), plain(batch), rtol=1e-4, atol=1e-5)


def test_default_precision_follows_the_cpu(monkeypatch):
    monkeypatch.setattr(precision, "native_bf16_features", lambda: ("amx_bf16",))
    assert precision.default_precision("cpu")[0] == "bf16-mixed"
    assert precision.default_precision("gpu")[0] == "32-true"  # Lightning's own choice
    assert precision.default_precision("cpu", RelativeBaseline)[0] == "32-true"  # too small
    assert precision.default_precision("cpu", FullImagePolicy)[0] == "bf16-mixed"
    monkeypatch.setattr(precision, "native_bf16_features", lambda: ())
    assert precision.default_precision("cpu")[0] == "32-true"


@pytest.mark.parametrize(("features", "expected"), [(("avx512_bf16",), "bf16"), ((), "32")])
def test_cli_applies_the_policy_unless_precision_is_given(
    features, expected, tiny_dataset, monkeypatch, caplog
):
    monkeypatch.setattr(precision, "native_bf16_features", lambda: features)
    caplog.set_level("INFO")
    args = [
        "--model", "lit_attention.models.hard_attention.HardAttentionPolicy",
        "--data.root", str(tiny_dataset), "--trainer.accelerator", "cpu",
        "--trainer.logger", "false",
    ]  # fmt: skip
    assert cli_main(args, run=False).trainer.precision.startswith(expected)
    assert f"precision {expected}" in caplog.text  # the one line stating the choice
    given = cli_main([*args, "--trainer.precision", "64-true"], run=False)
    assert given.trainer.precision == "64-true"


def test_a_fit_names_its_cpu_bf16_features_and_threads():
    device = precision.compute_device("cpu")
    assert device.endswith(f", {torch.get_num_threads()} threads")
    assert ("no native bf16" in device) != bool(precision.native_bf16_features())
