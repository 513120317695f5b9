"""Shared fixtures: tiny datasets made by the project's own generator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from lit_attention import keys
from lit_attention.data.generate import GenerationConfig, generate_dataset
from lit_attention.preprocess import network_inputs

TINY = GenerationConfig(
    scene="scene1", distractors="scene", demos=10, test_trajectories=3, width=64, height=48
)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """A 10-demo, 64x48 Scene 1 dataset with 3 test trajectories (about two seconds)."""
    root = tmp_path_factory.mktemp("data") / "tiny"
    return generate_dataset(TINY, root)


@pytest.fixture(scope="session")
def tiny_dsae(tmp_path_factory) -> Path:
    """An untrained 4-keypoint DSAE checkpoint (for the controllers built on one)."""
    from lit_attention.models.dsae import DeepSpatialAutoencoder

    torch.manual_seed(0)
    model = DeepSpatialAutoencoder(keypoints=4)
    path = tmp_path_factory.mktemp("dsae") / "dsae.ckpt"
    torch.save({"hyper_parameters": dict(model.hparams), "state_dict": model.state_dict()}, path)
    return path


def synthetic_batch(policy, batch: int = 4) -> dict[str, torch.Tensor]:
    """Random frames, target pixels, poses and actions, preprocessed for ``policy``."""
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (batch, 96, 128, 3), dtype=np.uint8)
    pixels = rng.uniform([0, 0], [128, 96], (batch, 2))
    poses = rng.normal(size=(batch, 6))
    inputs = network_inputs(images, pixels, poses, policy.input_spec)
    out = {k: torch.from_numpy(v) for k, v in inputs.items()}
    out[keys.ACTION] = torch.from_numpy(rng.normal(size=(batch, 6)).astype(np.float32))
    return out


@pytest.fixture(scope="session")
def tiny_agent(tiny_dataset, tiny_dsae, tmp_path_factory) -> Path:
    """A PPO cropping agent on the tiny DSAE's keypoints, trained for one rollout."""
    from lit_attention.data.splits import split_demos
    from lit_attention.rl.agent import dsae_features, train_crop_agent

    train, val, _ = split_demos(10, 0.8)  # the tiny dataset's 10 demonstrations
    out = tmp_path_factory.mktemp("agent")
    train_crop_agent(tiny_dataset, (train, val), "ppo", 128, out,
                     features=dsae_features(tiny_dsae), inner_epochs=1)  # fmt: skip
    return out / "agent.zip"


@pytest.fixture(scope="session")
def tiny_stn(tmp_path_factory) -> Path:
    """An untrained MetaSTN checkpoint (for its retraining stage)."""
    from lit_attention.models.base import POLICY_CLASS_KEY
    from lit_attention.models.meta_stn import MetaSTNPolicy

    torch.manual_seed(0)
    policy = MetaSTNPolicy()
    path = tmp_path_factory.mktemp("stn") / "stn.ckpt"
    torch.save(
        {
            "hyper_parameters": dict(policy.hparams),
            "state_dict": policy.state_dict(),
            POLICY_CLASS_KEY: "lit_attention.models.meta_stn.MetaSTNPolicy",
        },
        path,
    )
    return path
