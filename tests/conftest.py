"""Shared fixtures: tiny datasets made by the project's own generator."""

from __future__ import annotations

from pathlib import Path

import pytest

from lit_attention.data.generate import GenerationConfig, generate_dataset

TINY = GenerationConfig(
    scene="scene1", distractors="scene", demos=10, test_trajectories=3, width=64, height=48
)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """A 10-demo, 64x48 Scene 1 dataset with 3 test trajectories (about two seconds)."""
    root = tmp_path_factory.mktemp("data") / "tiny"
    return generate_dataset(TINY, root)
