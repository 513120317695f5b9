"""Training the RL cropping agent with stable-baselines3 (thesis chapter 8; original code
section 5). ``train_crop_agent`` builds the environment over a dataset's training and
validation demonstrations, trains SAC or PPO on it, prints the crop-to-target pixel distance
on the validation demonstrations and logs it to the agent's TensorBoard run (thesis fig. 8.2)
and saves the agent.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.vec_env import VecTransposeImage

from lit_attention.nn.frozen import dsae_latents, load_dsae_encoder
from lit_attention.rl.crop_env import CropEnv, Features, agent_spaces

ALGORITHMS = {"sac": SAC, "ppo": PPO}
# original code section 5: gamma 1 (the only reward comes at the end of the walk)
HYPERPARAMETERS = {
    "sac": {"gamma": 1.0, "buffer_size": 1_000_000, "ent_coef": "auto"},
    "ppo": {"gamma": 1.0, "ent_coef": 0.01, "n_steps": 128, "batch_size": 32},  # 4 minibatches
}
DISTANCE_EVERY = 25_000  # steps between validation walks (thesis section 8.2)


def policy_name(feature_width: int | None) -> str:
    """stable-baselines3's policy for the agent's observation (a vector or image and centre)."""
    return "MlpPolicy" if feature_width is not None else "MultiInputPolicy"


def policy_spaces(feature_width: int | None) -> tuple[spaces.Space, spaces.Box]:
    """The spaces a trained agent's policy network holds: :func:`agent_spaces` with the image
    channels first, as stable-baselines3's ``VecTransposeImage`` hands the image to the network
    while it trains (its ``predict`` still takes the environment's channels-last image)."""
    observation, action = agent_spaces(feature_width)
    if isinstance(observation, spaces.Dict):
        observation = spaces.Dict({
            key: VecTransposeImage.transpose_space(space, key) if is_image_space(space) else space
            for key, space in observation.spaces.items()
        })  # fmt: skip
    return observation, action


def agent_network(algo: str, feature_width: int | None) -> torch.nn.Module:
    """An untrained policy network of the architecture ``train_crop_agent`` trains (the
    algorithm's default policy on :func:`policy_spaces`), for weights that come from elsewhere
    (a crop controller's checkpoint); frozen, in eval mode."""
    observation, action = policy_spaces(feature_width)
    network = ALGORITHMS[algo].policy_aliases[policy_name(feature_width)]
    agent = network(observation, action, lr_schedule=lambda _: 0.0)
    return agent.requires_grad_(False).eval()


def check_replay_memory(buffer_size: int, feature_width: int | None) -> None:
    """Refuse a SAC replay buffer larger than this machine's memory (stable-baselines3 would
    only warn, then fail to allocate it): it holds every transition's observation twice."""
    observation, _ = agent_spaces(feature_width)
    parts = observation.spaces.values() if isinstance(observation, spaces.Dict) else [observation]
    per_transition = 2 * sum(int(np.prod(part.shape)) * part.dtype.itemsize for part in parts)
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if buffer_size * per_transition > memory:
        seen = "the image" if feature_width is None else f"{feature_width} features"
        fits = memory // (2 * per_transition)  # half the memory
        raise ValueError(
            f"SAC's replay buffer of {buffer_size} transitions of {seen} needs "
            f"{buffer_size * per_transition / 2**30:.1f} GiB, more than this machine's "
            f"{memory / 2**30:.1f} GiB; pass --buffer-size {fits} or fewer"
        )


def print_line(line: str) -> None:
    print(line, flush=True)  # as it happens, also into a pipe or a log file


class PixelDistanceLog(BaseCallback):
    """Every ``every`` steps, and once more when training ends, the mean pixel distance from
    the agent's deterministic crops to the target on the validation demonstrations (printed,
    logged and kept in ``history``); at each episode's end its reward terms.

    Each distance is measured after the update that follows its step. stable-baselines3 calls
    ``_on_step`` after an environment step but before the update after it (SAC's gradient
    step; PPO's training at the end of each 128-step rollout), and ``learn`` runs PPO on to
    the end of its last rollout. Measured in ``_on_step`` itself, the last entry was never the
    saved agent's: with ``timesteps`` 300, SAC took one more gradient step after it and PPO
    walked on to step 384 and trained on that rollout, so ``result.json``'s final distance
    (measured after ``learn``) disagreed with its history's last entry, at step 300. Here step
    N's distance is measured at step N + 1, or when training ends.
    """

    def __init__(
        self, env: CropEnv, every: int, planned: int, log: Callable[[str], None] = print_line
    ):
        super().__init__()
        self.env, self.every, self.planned, self.log = env, every, planned, log
        self.history: list[tuple[int, float]] = []
        self.due: int | None = None  # a step whose distance waits for the update after it

    def measure(self, step: int) -> None:
        distance = self.env.pixel_distance("val", self.env.walk("val"))
        self.logger.record("rl/val_pixel_distance", distance)
        self.history.append((step, distance))
        self.log(f"rl-crop step {step}/{self.planned}: validation crop-to-target distance "
                 f"{distance:.1f} px")  # fmt: skip

    def _on_step(self) -> bool:
        if self.due is not None:  # the update after step `due` has happened
            self.measure(self.due)
            self.logger.dump(self.due)
            self.due = None
        logged = False
        if self.num_timesteps % self.every == 0:
            self.due = self.num_timesteps
        for info in self.locals.get("infos", []):
            if "val_loss" in info:
                self.logger.record("rl/episode_val_loss", info["val_loss"])
                self.logger.record("rl/episode_pixel_distance", info["pixel_distance"])
                logged = True
        if logged:  # now, at this step: SAC writes its own logs only every 4 episodes
            self.logger.dump(self.num_timesteps)
        return True

    def _on_training_end(self) -> None:
        """The saved agent's distance, at the steps actually taken, ends the history."""
        self.due = None
        self.measure(self.num_timesteps)
        self.logger.dump(self.num_timesteps)


def planned_steps(algo: str, timesteps: int) -> int:
    """The environment steps ``learn(total_timesteps=timesteps)`` takes: PPO stops only after
    a whole rollout of ``n_steps``."""
    if algo == "ppo":
        rollout = HYPERPARAMETERS["ppo"]["n_steps"]
        return -(-timesteps // rollout) * rollout
    return timesteps


def dsae_features(checkpoint: str | Path) -> Features:
    """The keypoints of a frozen DSAE as the agent's observation features."""
    encoder = load_dsae_encoder(checkpoint)
    return lambda images: dsae_latents(encoder, images).numpy()


def train_crop_agent(
    root: str | Path,
    splits: tuple[range, range],
    algo: str,
    timesteps: int,
    out: str | Path,
    features: Features | None = None,
    inner_epochs: int = 3,
    every: int = DISTANCE_EVERY,
    seed: int = 0,
    buffer_size: int | None = None,
) -> dict:
    """Train an agent walking the ``splits`` (training and validation demonstrations) of the
    dataset at ``root``; writes ``OUT/agent.zip``, TensorBoard logs under ``OUT/tensorboard``
    and ``OUT/result.json`` (the validation pixel distances: ``history`` ends with the saved
    agent's, ``val_pixel_distance``, at ``timesteps``, the steps taken), and returns that
    summary."""
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose from {sorted(ALGORITHMS)}")
    if timesteps < 1 or every < 1:
        raise ValueError(f"--timesteps and --every must be positive, got {timesteps} and {every}")
    if buffer_size is not None and (algo != "sac" or buffer_size < 1):
        raise ValueError(
            f"buffer_size {buffer_size} is not allowed with {algo}: it sets SAC's replay "
            "buffer, a positive number of transitions (PPO has none)"
        )
    env = CropEnv(root, splits, features=features, inner_epochs=inner_epochs, seed=seed)
    options = dict(HYPERPARAMETERS[algo])
    if buffer_size is not None:
        options["buffer_size"] = buffer_size
    width = env.frames["train"]["features"].shape[1] if features is not None else None
    if algo == "sac":
        check_replay_memory(options["buffer_size"], width)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = ALGORITHMS[algo](
        policy_name(width), env, seed=seed, tensorboard_log=str(out / "tensorboard"), **options
    )
    env.predict = lambda observation: model.predict(observation, deterministic=True)[0]
    log = PixelDistanceLog(env, every, planned_steps(algo, timesteps))
    if log.planned != timesteps:
        print_line(f"rl-crop: {algo} trains in whole rollouts of {options['n_steps']} steps, "
                   f"so {timesteps} timesteps become {log.planned}")  # fmt: skip
    model.learn(total_timesteps=timesteps, callback=log, tb_log_name=algo, progress_bar=False)
    model.save(out / ".agent.tmp.zip")  # whole or not at all
    (out / ".agent.tmp.zip").replace(out / "agent.zip")
    summary = {
        "algo": algo, "timesteps": model.num_timesteps, "requested_timesteps": timesteps,
        "val_pixel_distance": log.history[-1][1],  # the saved agent's (see PixelDistanceLog)
        "history": log.history, "centre_pixel_distance": env.pixel_distance(
            "val", np.zeros((len(env.frames["val"]["starts"]), 2), np.float32)
        ),
    }  # fmt: skip
    tmp = out / ".result.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(out / "result.json")
    return summary
