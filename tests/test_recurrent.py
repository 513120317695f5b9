"""Recurrent controllers' parts: sizes of thesis table 7.1, stepping equals the sequence pass."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from datamodules.sequences import SequenceDataModule
from lit_attention import keys
from lit_attention.models.recurrent import RecurrentBaseline
from lit_attention.models.soft_attention import SoftAttentionPolicy
from lit_attention.nn.backbone import ConvEncoder, count_parameters
from lit_attention.nn.recurrent import (
    RECURRENT_BASELINE_HIDDEN,
    RECURRENT_CROP_HIDDEN,
    RECURRENT_FULL_HIDDEN,
    RecurrentHead,
    per_frame,
)
from lit_attention.nn.soft_attention import SOFT_CONTEXT_HIDDEN, SOFT_MASK_HIDDEN, SoftAttentionNet


def recurrent_baseline_size(channels: int, width: int, height: int, hidden: int) -> int:
    encoder = ConvEncoder(channels, width, height)
    return count_parameters(encoder) + count_parameters(RecurrentHead(encoder.output_dim, hidden))


def test_parameter_counts_match_thesis_table_7_1():
    assert count_parameters(RecurrentHead(6, RECURRENT_BASELINE_HIDDEN)) == 7_558  # 8K
    assert recurrent_baseline_size(3, 128, 96, RECURRENT_FULL_HIDDEN) == 860_694  # 860K
    assert recurrent_baseline_size(5, 128, 96, RECURRENT_FULL_HIDDEN) == 863_894  # 863K
    assert recurrent_baseline_size(5, 32, 24, RECURRENT_CROP_HIDDEN) == 132_374  # 132K
    assert count_parameters(SoftAttentionNet("context", SOFT_CONTEXT_HIDDEN)) == 3_694_279
    assert count_parameters(SoftAttentionNet("mask", SOFT_MASK_HIDDEN)) == 3_690_883  # 3.691M


def test_the_attention_weights_are_a_distribution_or_a_mask():
    images = torch.randn(2, 3, 5, 96, 128)
    _, context, _ = SoftAttentionNet("context", 16)(images)
    assert context.shape == (2, 3, 8, 12)
    assert torch.allclose(context.sum(dim=(-2, -1)), torch.ones(2, 3))
    _, mask, _ = SoftAttentionNet("mask", 16)(images)
    assert ((mask > 0) & (mask < 1)).all() and not torch.allclose(
        mask.sum((-2, -1)), context.sum((-2, -1))
    )


@pytest.mark.parametrize("mode", ["context", "mask"])
def test_stepping_one_frame_at_a_time_equals_the_sequence_pass(mode):
    torch.manual_seed(0)
    net = SoftAttentionNet(mode, 16).eval()  # BatchNorm with running statistics
    images = torch.randn(2, 4, 5, 96, 128)
    with torch.no_grad():
        whole, attention, _ = net(images)
        state, steps = None, []
        for t in range(4):
            action, _, state = net(images[:, t : t + 1], state)
            steps.append(action)
    assert torch.allclose(torch.cat(steps, dim=1), whole, atol=1e-5)
    assert attention.shape == (2, 4, 8, 12)


def _indexing_loop(net: SoftAttentionNet, images: torch.Tensor) -> torch.Tensor:
    """The soft attention equations written plainly, one ``values[:, t]`` per step."""
    values = net.cnn(images.flatten(0, 1)).unflatten(0, images.shape[:2]).flatten(3)
    values = values.transpose(2, 3)  # (B, T, L, d)
    h, c = net.initial_state(images.shape[0], images.device)
    latents = []
    for t in range(images.shape[1]):
        scores = net.attention(values[:, t], h)
        weight = torch.softmax(scores, -1) if net.mode == "context" else torch.sigmoid(scores)
        latent = weight[..., None] * values[:, t]
        latent = latent.sum(1) if net.mode == "context" else latent.flatten(1)
        h, c = net.lstm(latent, (h, c))
        latents.append(latent)
    return net.head(torch.stack(latents, 1).flatten(0, 1)).unflatten(0, images.shape[:2])


@pytest.mark.parametrize("mode", ["context", "mask"])
def test_the_sequence_pass_and_its_gradients_are_the_indexing_loops_to_the_bit(mode):
    torch.manual_seed(0)
    net = SoftAttentionNet(mode, 16, channels_last=False)
    images = torch.randn(2, 4, 5, 96, 128)
    grads = []
    for forward in (lambda: net(images)[0], lambda: _indexing_loop(net, images)):
        net.zero_grad()
        actions = forward()
        actions.square().mean().backward()
        grads.append((actions.detach(), [p.grad.clone() for p in net.parameters()]))
    (ours, our_grads), (loop, loop_grads) = grads
    assert torch.equal(ours, loop)
    assert all(torch.equal(a, b) for a, b in zip(our_grads, loop_grads, strict=True))


def test_the_recurrent_head_steps_like_its_sequence_and_ignores_later_padding():
    torch.manual_seed(0)
    head = RecurrentHead(6, 16)
    features = torch.randn(3, 5, 6)
    with torch.no_grad():
        whole, _ = head(features)
        state, steps = None, []
        for t in range(5):
            action, state = head(features[:, t : t + 1], state)
            steps.append(action)
        padded, _ = head(torch.cat([features, torch.zeros(3, 4, 6)], dim=1))
    assert torch.allclose(torch.cat(steps, dim=1), whole, atol=1e-6)
    assert torch.allclose(padded[:, :5], whole, atol=1e-6)


@pytest.mark.parametrize(
    "make",
    [lambda: SoftAttentionNet("context", 16), lambda: RecurrentBaseline("crop")],
    ids=["soft_context", "recurrent_crop"],
)
def test_padded_frames_neither_shape_the_real_steps_nor_batch_norms_statistics(make):
    def trained_on(padding: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        torch.manual_seed(0)
        model = make().train()
        frames = torch.randn(2, 3, 5, *shape)
        frames[1, 1:] = padding  # the second sequence is one frame long
        run = model.run if isinstance(model, RecurrentBaseline) else model
        actions = run(frames, None, mask)[0]
        stats = [m.running_mean.clone() for m in model.modules() if hasattr(m, "running_mean")]
        return actions[mask], stats

    shape = (96, 128) if isinstance(make(), SoftAttentionNet) else (24, 32)
    mask = torch.tensor([[True, True, True], [True, False, False]])
    zeros, zero_stats = trained_on(torch.zeros(2, 5, *shape))
    noise, noise_stats = trained_on(100 * torch.randn(2, 5, *shape))
    assert torch.equal(zeros, noise) and zero_stats
    assert all(torch.equal(a, b) for a, b in zip(zero_stats, noise_stats, strict=True))


def test_a_mask_of_real_steps_only_is_the_unmasked_pass():
    torch.manual_seed(0)
    encoder = ConvEncoder(5, 32, 24).train()
    frames = torch.randn(2, 3, 5, 24, 32)
    whole = per_frame(encoder, frames)
    assert torch.equal(per_frame(encoder, frames, torch.ones(2, 3, dtype=torch.bool)), whole)
    masked = per_frame(encoder, frames, torch.tensor([[True] * 3, [True, False, False]]))
    assert masked.shape == whole.shape and not masked[1, 1:].any()


def test_an_unknown_attention_mode_is_refused():
    with pytest.raises(ValueError, match="'hard' is not one of context, mask"):
        SoftAttentionNet("hard", 16)


@pytest.mark.parametrize(
    "policy",
    [
        lambda: SoftAttentionPolicy("context", hidden=16),
        lambda: SoftAttentionPolicy("mask", hidden=8),
        lambda: RecurrentBaseline("crop"),
        lambda: RecurrentBaseline("relative"),
    ],
    ids=["soft_context", "soft_mask", "recurrent_crop", "recurrent_relative"],
)
def test_acting_through_a_recorded_demonstration_replays_the_sequence_pass(policy, tiny_dataset):
    torch.manual_seed(0)
    policy = policy().eval()
    datamodule = SequenceDataModule(root=str(tiny_dataset))
    datamodule.use(policy.data_request())
    datamodule.setup("fit")
    batch = next(iter(datamodule.val_dataloader()))
    with torch.no_grad():
        whole = policy(batch)[0][batch[keys.MASK][0]]  # the first validation demonstration
    arrays = datamodule.dataset.arrays
    frames = torch.nonzero(
        torch.from_numpy(arrays[keys.DEMO_INDEX] == batch[keys.DEMO_INDEX][0, 0].item())
    )
    for _ in range(2):  # reset() starts every episode from a cleared state
        policy.reset()
        stepped = [
            policy.act(
                {key: arrays[key][i] for key in (keys.IMAGE, keys.TARGET_PIXEL, keys.RELATIVE_POSE)}
            )
            for i in frames.flatten().tolist()
        ]
        assert torch.allclose(torch.tensor(np.stack(stepped)).float(), whole, atol=1e-5)


def test_rollout_frames_overlay_the_attention_of_each_step(tiny_dataset):
    from lit_attention.data.cache import open_dataset
    from lit_attention.eval.visualise import annotate_frames, overlay_attention

    arrays = open_dataset(tiny_dataset).arrays
    observations = [
        {key: arrays[key][i] for key in (keys.IMAGE, keys.TARGET_PIXEL, keys.RELATIVE_POSE)}
        for i in range(3)
    ]
    for mode, threshold in (("context", None), ("mask", 0.5)):
        policy = SoftAttentionPolicy(mode, hidden=8).eval()
        assert policy.attention_threshold == threshold
        policy.reset()
        for obs in observations[:2]:
            policy.act(obs)
        assert [m.shape for m in policy.attention_maps] == [(8, 12)] * 2
        plain = annotate_frames(observations)
        shown = annotate_frames(observations, policy.gazes(observations))
        assert not np.array_equal(shown[0], plain[0]) and np.array_equal(shown[2], plain[2])
        policy.reset()
        assert policy.attention_maps == []
    half = np.zeros((8, 12), dtype=np.float32)
    half[:, 6:] = 1.0  # the right half is attended
    frame = overlay_attention(np.zeros((96, 128, 3), np.uint8), half, threshold=0.5)
    outlined = (frame == 255).all(axis=-1)
    assert outlined.any() and outlined[:, 64 - 8 : 64 + 8].any()  # the region's edge is drawn


def test_a_recurrent_policy_refuses_frame_batches():
    policy = RecurrentBaseline("relative")
    frames = {keys.INPUT: torch.zeros(4, 6), keys.ACTION: torch.zeros(4, 6)}
    with pytest.raises(ValueError, match="use data.class_path: datamodules.sequences"):
        policy.compute_loss(frames)
    with pytest.raises(ValueError, match="batch_by_demo does not apply"):
        SequenceDataModule(batch_by_demo=True)
    with pytest.raises(ValueError, match="run_length does not apply"):
        SequenceDataModule(run_length=8)


def test_the_epochs_train_loss_weighs_real_frames_as_val_loss_does(monkeypatch):
    model = RecurrentBaseline("relative")
    losses = iter([torch.tensor(1.0), torch.tensor(0.0)])  # a batch's mean over its real frames
    monkeypatch.setattr(model, "compute_loss", lambda batch: {"loss": next(losses)})
    logged: dict[str, torch.Tensor] = {}
    monkeypatch.setattr(model, "log", lambda name, value, **kwargs: logged.update({name: value}))
    model.on_train_epoch_start()
    for real in ([[True] * 3, [True, True, False]], [[True, False, False], [False] * 3]):
        mask = torch.tensor(real)
        model.training_step({keys.ACTION: torch.zeros(2, 3, 6), keys.MASK: mask}, 0)
    model.on_train_epoch_end()
    assert float(logged["train/loss"]) == pytest.approx(5 / 6)  # 5 frames at 1, 1 at 0
