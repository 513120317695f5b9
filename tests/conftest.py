"""Shared fixtures: tiny datasets made by the project's own generator."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from lit_attention import keys
from lit_attention.data.config import GenerationConfig
from lit_attention.data.generate import generate_dataset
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
def tiny_image_agent(tiny_dataset, tmp_path_factory) -> Path:
    """A PPO cropping agent on the 128x96 image, trained for one rollout."""
    from lit_attention.data.splits import split_demos
    from lit_attention.rl.agent import train_crop_agent

    train, val, _ = split_demos(10, 0.8)
    out = tmp_path_factory.mktemp("image_agent")
    train_crop_agent(tiny_dataset, (train, val), "ppo", 128, out, inner_epochs=1)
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


def _postgres_bin() -> Path | None:
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/pg_ctl"))
    return found[-1].parent if found else None


@pytest.fixture
def postgres_url():
    """A PostgreSQL server of the distribution's packages, in a temporary directory, on a free
    local port; stopped afterwards. Skipped where PostgreSQL is not installed (.ci/run
    installs it)."""
    import os
    import pwd
    import shutil
    import socket
    import tempfile

    binaries = _postgres_bin()
    if binaries is None:
        pytest.skip("PostgreSQL is not installed (apt-get install postgresql)")
    root = Path(tempfile.mkdtemp(prefix="lit-attention-postgres-"))  # pytest's tmp is 0700
    data, sockets = root / "data", root / "sockets"
    sockets.mkdir()
    as_user: list[str] = []
    if os.geteuid() == 0:  # initdb refuses to run as root
        user = pwd.getpwnam("postgres")
        for path in (root, sockets):
            os.chown(path, user.pw_uid, user.pw_gid)
        as_user = ["runuser", "-u", "postgres", "--"]
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]

    def run(*command: str) -> None:  # no pipes: the server would hold them open
        subprocess.run([*as_user, *command], check=True, timeout=120,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip

    run(str(binaries / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres")
    options = f"-p {port} -k {sockets} -c listen_addresses=127.0.0.1"
    log = str(root / "server.log")
    run(str(binaries / "pg_ctl"), "-D", str(data), "-o", options, "-l", log, "-w", "start")
    try:
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    finally:
        run(str(binaries / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)
