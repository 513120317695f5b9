"""Frozen DSAE encoders read from a ``DeepSpatialAutoencoder`` checkpoint, and their keypoints
of raw frames: what the keypoint controller, the heuristic crop, MetaSTN's localisation, the
RL cropping agent and the crop controller on its windows share.

A policy on a DSAE records the encoder's architecture (:func:`frozen_dsae`) in its own
hyperparameters, and the encoder's weights are part of its ``state_dict``: its checkpoint is
self-contained, rebuilt without the DSAE's file."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from lit_attention import keys
from lit_attention.common.checkpoints import CheckpointError, read_checkpoint
from lit_attention.nn.dsae import DSAEEncoder
from lit_attention.preprocess import BASE_SIZE, InputSpec, network_inputs

DSAE_INPUT = InputSpec("full", *BASE_SIZE)  # the whole 128x96 image
_ENCODER_PREFIX = "encoder."
_LOCATE_BATCH = 128  # frames per DSAE pass when locating windows


@torch.no_grad()
def dsae_latents(
    encoder: DSAEEncoder, images: np.ndarray, batch: int = _LOCATE_BATCH
) -> torch.Tensor:
    """The frozen ``encoder``'s latent (keypoints, ``(N, 2k)``) of uint8 frames
    ``(N, H, W, 3)`` of any size, in chunks of ``batch``, on the encoder's device."""
    device = next(encoder.parameters()).device
    chunks = []
    for start in range(0, len(images), batch):
        chunk = np.asarray(images[start : start + batch])
        inputs = network_inputs(
            chunk, np.zeros((len(chunk), 2)), np.zeros((len(chunk), 6)), DSAE_INPUT
        )
        chunks.append(encoder(torch.from_numpy(inputs[keys.INPUT]).to(device)))
    return torch.cat(chunks)


def frozen_dsae(
    checkpoint_path: str | Path | None, architecture: dict | None, keypoints: int | None = None
) -> tuple[DSAEEncoder, dict]:
    """A frozen DSAE encoder and its architecture (``keypoints``, ``channels_last``).

    With ``architecture`` (recorded in a policy's checkpoint, which carries the encoder's
    weights) the encoder is built without reading any file, its weights to come with the
    policy's ``state_dict``; otherwise it is read from ``checkpoint_path``."""
    if architecture is not None:
        keypoints, channels_last = architecture["keypoints"], architecture["channels_last"]
        encoder = DSAEEncoder(keypoints, channels_last=channels_last)
        return encoder.requires_grad_(False).eval(), dict(architecture)
    if checkpoint_path is None:
        raise ValueError("a DSAE is needed: pass model.dsae_checkpoint (a DeepSpatialAutoencoder "
                         "checkpoint)")  # fmt: skip
    if not Path(checkpoint_path).exists():
        raise ValueError(
            f"model.dsae_checkpoint {checkpoint_path} does not exist; train a DSAE first "
            "(lit-attention fit --config configs/dsae.yaml) and pass --model.dsae_checkpoint "
            "RUN/checkpoints/best-EPOCH.ckpt"
        )
    encoder = load_dsae_encoder(checkpoint_path, keypoints, option="model.dsae_checkpoint")
    channels_last = encoder.memory_format == torch.channels_last
    return encoder, {"keypoints": encoder.keypoints, "channels_last": channels_last}


def weights_key(module: torch.nn.Module) -> str:
    """A short key of a module's current weights (the DataModule's feature cache is valid for
    these weights only)."""
    digest = hashlib.sha256()
    for name, tensor in module.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]


def load_dsae_encoder(
    checkpoint_path: str | Path, keypoints: int | None = None, option: str = "DSAE checkpoint"
) -> DSAEEncoder:
    """The encoder of a ``DeepSpatialAutoencoder`` checkpoint, frozen, in eval mode (an error
    names the ``option`` that gave the path)."""
    checkpoint = read_checkpoint(checkpoint_path, option)
    hparams = checkpoint.get("hyper_parameters", {})
    stored = hparams.get("keypoints")
    state = {
        k[len(_ENCODER_PREFIX) :]: v
        for k, v in checkpoint.get("state_dict", {}).items()
        if k.startswith(_ENCODER_PREFIX)
    }
    if stored is None or not state:
        raise CheckpointError(f"{checkpoint_path} is not a DeepSpatialAutoencoder checkpoint")
    if keypoints is not None and keypoints != stored:
        raise ValueError(
            f"the DSAE checkpoint {checkpoint_path} has {stored} keypoints, the config says "
            f"{keypoints}; pass keypoints: {stored} or another checkpoint"
        )
    encoder = DSAEEncoder(stored, channels_last=hparams.get("channels_last", True))
    encoder.load_state_dict(state)
    encoder.requires_grad_(False)
    return encoder.eval()
