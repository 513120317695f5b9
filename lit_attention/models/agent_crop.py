"""The crop controller on an RL cropping agent's windows (thesis chapter 8, the RL agent).

``AgentCropPolicy``: hard attention whose window a trained cropping agent places
(``lit-attention rl-crop``). At each frame the agent sees what it saw in its environment
(``CropEnv``: the 128x96 image, or a frozen DSAE's keypoints, and its previous crop centre) and
moves the centre; the CoordConv crop network is trained on those crops and acts on them in
closed loop. It reads no privileged input: the target pixel is never used.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lit_attention import keys
from lit_attention.models.base import LEARNING_RATE
from lit_attention.models.hard_attention import HardAttentionPolicy
from lit_attention.nn.frozen import dsae_latents, frozen_dsae
from lit_attention.nn.stn import grid_to_pixels
from lit_attention.policy import Gaze, acted_gazes
from lit_attention.preprocess import BASE_SIZE, resize_images, window_boxes
from lit_attention.rl.crop_env import agent_observation, move_centre, walk

AGENT_ALGORITHMS = ("sac", "ppo")


def load_agent(path: str, algo: str) -> torch.nn.Module:
    """The policy network of an agent saved by ``rl-crop``, frozen, in eval mode. The file is
    stable-baselines3's zip, which unpickles its spaces: load only agents you trained."""
    from lit_attention.rl.agent import ALGORITHMS

    if algo not in AGENT_ALGORITHMS:
        raise ValueError(f"unknown agent algorithm {algo!r}; choose one of sac, ppo")
    try:
        agent = ALGORITHMS[algo].load(path, device="cpu").policy
    except AttributeError as error:  # another algorithm's policy has other parts
        raise ValueError(
            f"the agent {path} is not a {algo} agent ({error}); pass the algo it was trained "
            "with (sac or ppo)"
        ) from error
    agent.requires_grad_(False)
    return agent.eval()


def frozen_agent(
    path: str | None, algo: str, feature_width: int | None, architecture: dict | None
) -> tuple[torch.nn.Module, dict]:
    """The agent's frozen policy network and its architecture (``algo``, ``feature_width``).

    With ``architecture`` (recorded in a crop controller's checkpoint, which carries the
    network's weights) the network is built without reading ``agent.zip``; otherwise it is
    read from ``path`` and must observe what ``feature_width`` says (the image or that many
    DSAE features)."""
    from lit_attention.rl.agent import agent_network, policy_spaces

    if architecture is not None:
        return agent_network(architecture["algo"], architecture["feature_width"]), architecture
    if path is None or not Path(path).is_file():
        raise ValueError(
            f"model.agent {path} does not exist; train an agent first (lit-attention rl-crop "
            "--out DIR) and pass --model.agent DIR/agent.zip"
        )
    agent = load_agent(path, algo)
    wanted, _ = policy_spaces(feature_width)
    if agent.observation_space != wanted:
        seen = "the image" if feature_width is None else f"{feature_width // 2} keypoints"
        raise ValueError(
            f"the agent {path} does not observe {seen} (its observation space is "
            f"{agent.observation_space}); pass the dsae_checkpoint it was trained with, or none"
        )
    return agent, {"algo": algo, "feature_width": feature_width}


class AgentCropPolicy(HardAttentionPolicy):
    """The CoordConv crop net on the windows of a trained RL cropping agent. Its checkpoint
    carries the agent's network and the DSAE's encoder: it needs neither file again.

    Args:
        agent: the agent ``rl-crop`` saved (``OUT/agent.zip``).
        algo: the algorithm it was trained with (``sac`` or ``ppo``).
        dsae_checkpoint: the DSAE whose keypoints the agent observes (``rl-crop --observation
            keypoints``); ``None`` for an agent on the image.
        window_width, window_height: the agent's window (``rl-crop`` trains 32x24).
        encoding, pe_levels, lr, weight_decay, align_weight, channels_last: as for
            ``HardAttentionPolicy``.
        dsae, agent_network: the DSAE's and the agent's architectures, recorded in the
            checkpoint (not settings for configs).
    """

    def __init__(
        self,
        agent: str | None = None,
        algo: str = "sac",
        dsae_checkpoint: str | None = None,
        window_width: int = 32,
        window_height: int = 24,
        encoding: str = "coord",
        pe_levels: int = 1,
        lr: float = LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
        channels_last: bool = True,
        dsae: dict | None = None,
        agent_network: dict | None = None,
    ):
        super().__init__(window_width, window_height, encoding, pe_levels, lr, weight_decay,
                         align_weight, channels_last)  # fmt: skip
        self.save_hyperparameters()
        self.locator = None
        if dsae_checkpoint is not None or dsae is not None:
            self.locator, self.hparams["dsae"] = frozen_dsae(dsae_checkpoint, dsae)
        width = None if self.locator is None else 2 * self.locator.keypoints
        self.agent, self.hparams["agent_network"] = frozen_agent(agent, algo, width, agent_network)
        self.window_size = (window_width, window_height)
        self._grid_centre = np.zeros(2, np.float32)  # the previous crop centre, in [-1, 1]
        self.window_history: list[np.ndarray] = []  # the box of every act() this episode

    def train(self, mode: bool = True) -> AgentCropPolicy:
        super().train(mode)
        self.agent.eval()  # frozen
        if self.locator is not None:
            self.locator.eval()
        return self

    # --- the agent's walk ---------------------------------------------------------------
    def _seen(self, images: np.ndarray) -> np.ndarray:
        """What the agent observes of each frame: the 128x96 image or the DSAE keypoints."""
        frames = resize_images(np.asarray(images), *BASE_SIZE)
        return frames if self.locator is None else dsae_latents(self.locator, frames).cpu().numpy()

    @torch.no_grad()
    def _predict(self, observation: Any) -> np.ndarray:
        with torch.autocast(self.device.type, enabled=False):  # the agent trained in fp32
            return self.agent.predict(observation, deterministic=True)[0]

    def window_centres(self, images: np.ndarray, target_pixels: np.ndarray) -> np.ndarray:
        """The agent's crop centres along one demonstration (frames in order, as the
        DataModule passes them), in the frames' pixels; the target pixels are not read."""
        seen = self._seen(images)
        features = self.locator is not None
        starts = np.zeros(len(seen), bool)
        starts[:1] = True
        centres = walk(
            self._predict,
            lambda i, centre: agent_observation(seen[i], centre, features),
            starts,
            self.window_size,
        )
        return grid_to_pixels(centres.astype(np.float64), np.array(images.shape[2:0:-1]))

    # --- closed loop ----------------------------------------------------------------------
    def reset(self) -> None:
        super().reset()
        self._grid_centre = np.zeros(2, np.float32)
        self.window_history = []

    def observation_centre(self, observation: dict[str, Any]) -> np.ndarray:
        """One step of the agent: the window of this frame, moved from the last frame's
        (``act`` calls it once a frame); its box is kept for the rollout frames."""
        image = np.asarray(observation[keys.IMAGE])
        seen = self._seen(image[None])[0]
        action = self._predict(agent_observation(seen, self._grid_centre, self.locator is not None))
        first = not self.window_history
        self._grid_centre = move_centre(self._grid_centre, action, self.window_size, first)
        size = image.shape[1::-1]
        centre = grid_to_pixels(self._grid_centre.astype(np.float64)[None], np.array(size))
        self.window_history.append(window_boxes(centre, self.input_spec, size)[0])
        return centre

    def window(self, observation: dict[str, Any]) -> np.ndarray | None:
        """The box of the latest ``act`` (the window moves with the episode, so a frame's own
        box is ``window_history[t]``)."""
        return self.window_history[-1] if self.window_history else None

    def gazes(self, observations: Sequence[dict[str, Any]]) -> list[Gaze | None]:
        """The box of every ``act`` of the episode, in order (none after the last)."""
        return acted_gazes([Gaze(box=box) for box in self.window_history], observations)
