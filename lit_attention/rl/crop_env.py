"""``CropEnv``: the RL cropping agent's environment (thesis chapter 8; original code section 5).

An episode walks through every training frame of a dataset cache, demonstration by
demonstration. At each frame the agent sees the frame (the image, or a frozen DSAE's
keypoints) and the previous crop centre, and moves the centre by its action: an offset in
``[-1, 1]^2`` in units of half the image, the window kept inside the image. Rewards are 0
until the last frame; then a CoordConv crop network is trained on the agent's crops for a
small budget (``inner_epochs``) and the reward is minus its validation loss, on crops from a
deterministic walk of the agent over the validation demonstrations (``predict``, attached by
the trainer; the image centre until one is attached). Target pixels are read only to report
how far the crops are from the target (``info["pixel_distance"]``), never by the agent.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from lit_attention import keys
from lit_attention.data.cache import open_dataset
from lit_attention.nn.backbone import ConvPolicyNet
from lit_attention.nn.stn import grid_to_pixels
from lit_attention.preprocess import BASE_SIZE, InputSpec, network_inputs, resize_images

INNER_LR = 1e-4  # the CoordConv crop network's Adam (original code section 4)
INNER_BATCH = 32
Observation = dict[str, np.ndarray] | np.ndarray
Predict = Callable[[Observation], np.ndarray]
"""An agent's deterministic action for one observation."""
Features = Callable[[np.ndarray], np.ndarray]
"""Frozen features (e.g. DSAE keypoints) of uint8 128x96 frames ``(N, 96, 128, 3)``."""


def agent_spaces(feature_width: int | None) -> tuple[spaces.Space, spaces.Box]:
    """The agent's observation and action spaces: the 128x96 image and its previous centre
    (``feature_width`` ``None``), or ``feature_width`` features and the centre in one vector;
    the action moves the centre, in [-1, 1]."""
    action = spaces.Box(-1.0, 1.0, (2,), np.float32)
    if feature_width is not None:
        return spaces.Box(-np.inf, np.inf, (feature_width + 2,), np.float32), action
    image = spaces.Box(0, 255, (BASE_SIZE[1], BASE_SIZE[0], 3), np.uint8)
    centre = spaces.Box(-1.0, 1.0, (2,), np.float32)
    return spaces.Dict({"image": image, "centre": centre}), action


def agent_observation(frame: np.ndarray, centre: np.ndarray, features: bool) -> Observation:
    """What the agent sees at one frame: the 128x96 image (or the frame's features, for a
    feature agent) and the previous crop centre in ``[-1, 1]``."""
    if features:
        return np.concatenate([frame, centre]).astype(np.float32)
    return {"image": frame, "centre": np.asarray(centre, np.float32)}


def move_centre(
    centre: np.ndarray, action: np.ndarray, window: tuple[int, int], first: bool
) -> np.ndarray:
    """The next crop centre: the action's offset from the previous one (from the image
    centre at a demonstration's first frame), the ``window`` (width, height in 128x96
    pixels) kept inside the image."""
    start = np.zeros(2) if first else centre
    limit = 1 - np.array(window) / np.array(BASE_SIZE)
    return np.clip(start + np.clip(action, -1, 1), -limit, limit).astype(np.float32)


def walk(
    predict: Predict,
    observe: Callable[[int, np.ndarray], Observation],
    starts: np.ndarray,
    window: tuple[int, int],
) -> np.ndarray:
    """Crop centres ``(N, 2)`` in ``[-1, 1]`` of an agent walking N frames in order:
    ``observe(i, previous_centre)`` is what it sees at frame i, and ``starts[i]`` marks the
    first frame of a demonstration (where the centre restarts at the image centre)."""
    centres, centre = [], np.zeros(2, np.float32)
    for i, first in enumerate(starts):
        if first:
            centre = np.zeros(2, np.float32)
        centre = move_centre(centre, predict(observe(i, centre)), window, bool(first))
        centres.append(centre)
    return np.stack(centres)


class CropEnv(gym.Env):
    """Crop placement over a dataset's training demonstrations.

    Args:
        root: dataset cache.
        splits: the demonstrations the agent walks and those that validate its crops.
        window: crop width and height in pixels of the 128x96 image (32x24).
        features: frozen features of the frames for the observation; ``None``: the image.
        inner_epochs: epochs of CoordConv training for the terminal reward.
        seed: seed of the inner network's initialisation and batches.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        root: str | Path,
        splits: tuple[range, range],
        window: tuple[int, int] = (32, 24),
        features: Features | None = None,
        inner_epochs: int = 3,
        seed: int = 0,
    ):
        if inner_epochs < 1:
            raise ValueError(f"inner_epochs must be at least 1, got {inner_epochs}")
        dataset = open_dataset(root)
        arrays = dataset.arrays
        slices = dataset.demo_slices()
        self.input_spec = InputSpec("crop", *window, coord=True)
        self.window = window
        self.frames: dict[str, dict[str, np.ndarray]] = {}
        for name, demos in zip(("train", "val"), splits, strict=True):
            rows = np.concatenate([np.arange(slices[d].start, slices[d].stop) for d in demos])
            images = resize_images(np.asarray(arrays[keys.IMAGE][rows]), *BASE_SIZE)
            scale = np.array(BASE_SIZE) / np.asarray(arrays[keys.IMAGE]).shape[2:0:-1]
            self.frames[name] = {
                keys.IMAGE: images,
                keys.ACTION: np.asarray(arrays[keys.ACTION][rows], dtype=np.float32),
                keys.TARGET_PIXEL: np.asarray(arrays[keys.TARGET_PIXEL][rows]) * scale,
                "starts": np.r_[True, np.diff(np.asarray(arrays[keys.DEMO_INDEX][rows])) != 0],
                "features": None if features is None else features(images).astype(np.float32),
            }
        self.use_features = features is not None
        self.inner_epochs = inner_epochs
        self.seed_value = seed
        self.predict: Predict | None = None
        width = self.frames["train"]["features"].shape[1] if self.use_features else None
        self.observation_space, self.action_space = agent_spaces(width)
        self._step = 0
        self._centre = np.zeros(2, np.float32)
        self._centres: list[np.ndarray] = []

    # --- the walk -----------------------------------------------------------------------
    def observation(self, split: str, index: int, centre: np.ndarray) -> Observation:
        frames = self.frames[split]
        seen = frames["features"][index] if self.use_features else frames[keys.IMAGE][index].copy()
        return agent_observation(seen, centre, self.use_features)

    def moved(self, centre: np.ndarray, action: np.ndarray, first: bool) -> np.ndarray:
        return move_centre(centre, action, self.window, first)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._step, self._centre, self._centres = 0, np.zeros(2, np.float32), []
        return self.observation("train", 0, self._centre), {}

    def step(self, action: np.ndarray):
        frames = self.frames["train"]
        self._centre = self.moved(self._centre, np.asarray(action), frames["starts"][self._step])
        self._centres.append(self._centre)
        self._step += 1
        done = self._step == len(frames[keys.IMAGE])
        if not done:
            next_centre = np.zeros(2, np.float32) if frames["starts"][self._step] else self._centre
            return self.observation("train", self._step, next_centre), 0.0, False, False, {}
        centres = np.stack(self._centres)
        info = {"pixel_distance": self.pixel_distance("train", centres)}
        val_centres = self.walk("val")
        info["val_pixel_distance"] = self.pixel_distance("val", val_centres)
        info["val_loss"] = self.inner_loss(centres, val_centres)
        observation = self.observation("train", len(centres) - 1, self._centre)
        return observation, -info["val_loss"], True, False, info

    def walk(self, split: str) -> np.ndarray:
        """Crop centres ``(N, 2)`` in ``[-1, 1]`` of a deterministic walk of the attached
        agent over a split (the image centre while none is attached)."""
        starts = self.frames[split]["starts"]
        if self.predict is None:
            return np.zeros((len(starts), 2), np.float32)
        return walk(
            self.predict, lambda i, centre: self.observation(split, i, centre), starts, self.window
        )

    def pixel_distance(self, split: str, centres: np.ndarray) -> float:
        """Mean distance in 128x96 pixels from the crop centres to the target pixel."""
        pixels = grid_to_pixels(centres, np.array(BASE_SIZE))
        target = self.frames[split][keys.TARGET_PIXEL]
        finite = np.isfinite(target).all(axis=1)
        return float(np.linalg.norm(pixels[finite] - target[finite], axis=1).mean())

    # --- the reward ---------------------------------------------------------------------
    def crops(self, split: str, centres: np.ndarray) -> torch.Tensor:
        frames = self.frames[split]
        pixels = grid_to_pixels(centres, np.array(BASE_SIZE))
        poses = np.zeros((len(pixels), 6))
        return torch.from_numpy(
            network_inputs(frames[keys.IMAGE], pixels, poses, self.input_spec)[keys.INPUT]
        )

    def inner_loss(self, train_centres: np.ndarray, val_centres: np.ndarray) -> float:
        """Validation MSE of a CoordConv crop network trained on the agent's crops."""
        generator = torch.Generator().manual_seed(self.seed_value)
        with torch.random.fork_rng():
            torch.manual_seed(self.seed_value)
            net = ConvPolicyNet(
                self.input_spec.channels, self.input_spec.width, self.input_spec.height
            )
        optimiser = torch.optim.Adam(net.parameters(), lr=INNER_LR)
        inputs = self.crops("train", train_centres)
        targets = torch.from_numpy(self.frames["train"][keys.ACTION])
        net.train()
        for _ in range(self.inner_epochs):
            for batch in torch.randperm(len(inputs), generator=generator).split(INNER_BATCH):
                loss = torch.nn.functional.mse_loss(net(inputs[batch]), targets[batch])
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
        net.eval()
        with torch.no_grad():
            predicted = net(self.crops("val", val_centres))
        return float(
            torch.nn.functional.mse_loss(
                predicted, torch.from_numpy(self.frames["val"][keys.ACTION])
            )
        )
