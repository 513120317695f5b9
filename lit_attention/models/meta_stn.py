"""``MetaSTNPolicy``: hard attention whose window a meta-learned spatial transformer places
(thesis chapter 8; original code sections 3-4).

A localisation network reads the full 128x96 image (with the global CoordConv maps: 5
channels) and puts a window's centre ``(tx, ty)``; the attention transformer samples the
window at a fixed scale ``s`` (0.5: 64x48, 0.25: 32x24); the controller is the CoordConv crop
network on it (the sampled coordinate maps are its CoordConv channels). Training uses manual
optimisation (``automatic_optimization = False``), one epoch as in the original:

1. the plain pass: for each ``D_train`` batch one SGD step of the controller (lr 0.1) on the
   windows the localisation network currently places (held fixed);
2. the meta pass: for each (``D_train``, ``D_meta``) batch pair an inner SGD step of the
   controller taken functionally, and one step of the localisation network (SGD lr 0.01,
   momentum 0.9, weight decay 1e-4) on the adapted controller's ``D_meta`` loss, through
   the second-order path (:func:`lit_attention.nn.meta.meta_loss`).

``ReduceLROnPlateau`` (x0.5, patience 5) on the held-out ``val/loss`` steps both optimisers;
early stopping (patience 15) is a callback of the config. Options of the thesis: guided
initialisation (the first epochs train only the regressor, to put the window on a chosen
DSAE keypoint) and scale annealing (the scale shrinks from 1 to ``scale``, and the
regressor reads it). Batches come from
:class:`datamodules.meta.MetaDataModule`. In rollouts the policy runs the localisation
network on the raw frame (no privileged input) and reports its window for the drawn box;
``val/window_target_distance_px`` logs how far the windows' centres are from the target
pixel on the held-out split (a metric only: the policy never reads the target).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from lit_attention import keys
from lit_attention.common.checkpoints import init_kwargs, read_checkpoint
from lit_attention.models.base import LEARNING_RATE, BasePolicy, policy_from_checkpoint
from lit_attention.nn.backbone import ConvPolicyNet
from lit_attention.nn.dsae import keypoint_pixels
from lit_attention.nn.frozen import frozen_dsae
from lit_attention.nn.meta import meta_loss
from lit_attention.nn.stn import (
    SAMPLERS,
    KeypointLocalisation,
    LocalisationCNN,
    STNPolicyNet,
    grid_to_pixels,
    pixels_to_grid,
)
from lit_attention.preprocess import BASE_SIZE, InputSpec

CONTROLLER_LR = 0.1  # controller SGD, plain pass and inner step (original code section 4)
LOCALISATION_LR = 0.01  # localisation SGD (original code section 4)
LOCALISATION_MOMENTUM = 0.9
LOCALISATION_WEIGHT_DECAY = 1e-4
PLATEAU_FACTOR = 0.5  # ReduceLROnPlateau on the held-out loss (original code section 4)
PLATEAU_PATIENCE = 5
GUIDE_EPOCHS = 10  # guided initialisation: 10 epochs of Adam 1e-3 on the regressor only
GUIDE_LR = 1e-3
ANNEAL_RATE = 0.02  # scale annealing: max(s, exp(-0.02 epoch)) (original code section 3)
LOCALISATIONS = ("cnn", "dsae")
STN_INPUT = InputSpec("full", *BASE_SIZE, coord=True)  # RGB + global coordinate maps


class MetaSTNPolicy(BasePolicy):
    """MetaSTN: a meta-learned window on the 128x96 image and a crop controller on it.

    Args:
        scale: window scale ``s`` of the image's width and height (0.5: 64x48, 0.25: 32x24).
        localisation: ``cnn`` (conv 5 s4, 5 s2, 5 s2, MLP 64 -> 2) or ``dsae`` (a pretrained
            DSAE's keypoints, fine-tuned, MLP 64 -> 64 -> 2).
        dsae_checkpoint: the DSAE for ``localisation: dsae``.
        sampler: ``bilinear`` or ``linearised`` (linearised multi-sampling).
        controller_lr: SGD learning rate of the controller and of the inner step (0.1).
        localisation_lr: SGD learning rate of the localisation network (0.01).
        guide_keypoint: guided initialisation (``dsae`` only): for the first
            ``guide_epochs`` epochs only the regressor trains (Adam 1e-3), to put the window
            on this keypoint of the pretrained DSAE (the feature-index sweep's choice).
        guide_epochs: epochs of guided initialisation (original code: 10).
        anneal: scale annealing: the window scale starts at 1 and shrinks as
            ``max(scale, exp(-0.02 epoch))``, fed to the regressor as an input; the window's
            pixel size is always that of ``scale``.
        dsae: the DSAE's architecture, recorded from ``dsae_checkpoint``; a checkpoint is
            rebuilt from it without the DSAE's file (not a setting for configs).
    """

    automatic_optimization = False
    trains_faster_in_fp32 = True  # second-order gradients stay in fp32 (no bf16 autocast)

    def __init__(
        self,
        scale: float = 0.5,
        localisation: str = "cnn",
        dsae_checkpoint: str | None = None,
        sampler: str = "bilinear",
        controller_lr: float = CONTROLLER_LR,
        localisation_lr: float = LOCALISATION_LR,
        guide_keypoint: int | None = None,
        guide_epochs: int = GUIDE_EPOCHS,
        anneal: bool = False,
        dsae: dict | None = None,
    ):
        super().__init__(lr=controller_lr)
        if localisation not in LOCALISATIONS:
            raise ValueError(
                f"unknown localisation {localisation!r}; choose from {list(LOCALISATIONS)}"
            )
        if localisation == "dsae" and dsae_checkpoint is None and dsae is None:
            raise ValueError("localisation: dsae needs model.dsae_checkpoint")
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}; choose from {sorted(SAMPLERS)}")
        width, height = round(BASE_SIZE[0] * scale), round(BASE_SIZE[1] * scale)
        if not (0 < scale <= 1 and width >= 8 and height >= 8):
            raise ValueError(f"scale must be in (0, 1] with a window of at least 8x8, got {scale}")
        if localisation_lr <= 0:
            raise ValueError(f"localisation_lr must be positive, got {localisation_lr}")
        if guide_keypoint is not None and localisation != "dsae":
            raise ValueError("guide_keypoint needs localisation: dsae (it follows a keypoint)")
        if guide_epochs < 0:
            raise ValueError(f"guide_epochs must be >= 0, got {guide_epochs}")
        self.save_hyperparameters()
        self.scale = scale
        self.localisation_lr = localisation_lr
        self.anneal = anneal
        self.guide_keypoint = guide_keypoint
        self.guide_epochs = guide_epochs if guide_keypoint is not None else 0
        self.input_spec = STN_INPUT
        self.dsae_architecture: dict | None = None  # the DSAE's, recorded to rebuild without it
        if localisation == "dsae":
            encoder, self.dsae_architecture = frozen_dsae(dsae_checkpoint, dsae)
            self.hparams["dsae"] = self.dsae_architecture
            encoder.requires_grad_(True)
            if guide_keypoint is not None and not 0 <= guide_keypoint < encoder.keypoints:
                raise ValueError(
                    f"guide_keypoint {guide_keypoint} is not a keypoint of the DSAE "
                    f"(0..{encoder.keypoints - 1})"
                )
            locate = KeypointLocalisation(encoder, encoder.latent_dim, scale_input=anneal)
        else:
            locate = LocalisationCNN(STN_INPUT.channels, *BASE_SIZE, scale_input=anneal)
        controller = ConvPolicyNet(STN_INPUT.channels, width, height)
        start = 1.0 if anneal else scale
        self.net = STNPolicyNet(locate, controller, (width, height), start, sampler, anneal)
        self.last_centres: torch.Tensor | None = None  # (B, 2) of the latest forward pass

    # --- the network --------------------------------------------------------------------
    def guide_targets(self, images: torch.Tensor) -> torch.Tensor:
        """The guide keypoint of the pretrained DSAE as window centres ``(B, 2)``, from the
        encoder in eval mode, as the keypoint was chosen (batch norm's running statistics, not
        the batch's, and left as they are)."""
        encoder = self.net.locate.encoder
        training = encoder.training
        with torch.no_grad():
            latent = encoder.eval()(images[:, :3])
        encoder.train(training)
        pixels = keypoint_pixels(latent, *BASE_SIZE)[:, self.guide_keypoint]
        return pixels_to_grid(pixels, pixels.new_tensor(BASE_SIZE))

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        actions, self.last_centres = self.net(batch[keys.INPUT])
        return actions

    # --- training -----------------------------------------------------------------------
    def guiding(self) -> bool:
        return self.current_epoch < self.guide_epochs

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        train, meta = batch
        controller_optimiser, locate_optimiser, guide_optimiser = self.optimizers()
        if self.guiding():  # guided initialisation: the regressor onto the keypoint
            if meta is not None:
                return None  # one pass over D_train an epoch
            images = train[keys.INPUT]
            loss = F.mse_loss(self.net.centres(images), self.guide_targets(images))
            guide_optimiser.zero_grad()
            self.manual_backward(loss)
            guide_optimiser.step()
            name = "guide"
        elif meta is None:  # the plain pass: the controller on the current windows
            images = train[keys.INPUT]
            with torch.no_grad():
                windows = self.net.crop(images, self.net.centres(images))
            loss = self.losses(self.net.controller(windows), train[keys.ACTION])["loss"]
            controller_optimiser.zero_grad()
            self.manual_backward(loss)
            controller_optimiser.step()
            name = "plain"
        else:
            loss = meta_loss(
                self.net.controller, self.net.centres, self.net.crop,
                (train[keys.INPUT], train[keys.ACTION]), (meta[keys.INPUT], meta[keys.ACTION]),
                inner_lr=controller_optimiser.param_groups[0]["lr"],
            )  # fmt: skip
            locate_optimiser.zero_grad()
            self.manual_backward(loss)
            locate_optimiser.step()
            name = "meta"
        total, count = self._pass_sums.get(name, (0.0, 0))
        self._pass_sums[name] = (total + loss.detach(), count + 1)  # batch means
        return loss

    def on_train_epoch_start(self) -> None:
        self._pass_sums: dict[str, tuple[torch.Tensor | float, int]] = {}
        if self.anneal:
            shrunk = math.exp(-ANNEAL_RATE * self.current_epoch)
            self.net.current_scale.fill_(max(self.scale, shrunk))

    def on_train_epoch_end(self) -> None:
        for name, (total, count) in self._pass_sums.items():  # the plain and the meta pass
            self.log(f"train/{name}_loss", total / count, sync_dist=True)
        self.log("train/scale", self.net.current_scale)

    def on_validation_epoch_start(self) -> None:
        self._val_sum, self._val_count = 0.0, 0

    def on_validation_epoch_end(self) -> None:
        super().on_validation_epoch_end()
        # Manual optimisation steps its schedulers itself, on this epoch's val/loss (the
        # mean over samples and ranks, as logged; the validation runs before
        # on_train_epoch_end), during fit only (a later `validate` has no schedulers).
        fitting = self.trainer.state.fn == "fit" and not self.trainer.sanity_checking
        if not fitting or self.guiding():  # the same on every rank: all of them gather
            return
        local = torch.tensor([float(self._val_sum), float(self._val_count)], device=self.device)
        total, count = self.all_gather(local).reshape(-1, 2).sum(dim=0)
        for scheduler in self.lr_schedulers() if count > 0 else []:
            scheduler.step(total / count)

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        loss = super().validation_step(batch, batch_idx)  # runs the net: last_centres
        size = len(batch[keys.ACTION])
        self._val_sum, self._val_count = (
            self._val_sum + loss.detach() * size,
            self._val_count + size,
        )
        if keys.TARGET_PIXEL in batch:  # where the window looks (privileged; a metric only)
            centres = self.last_centres
            pixels = grid_to_pixels(centres, centres.new_tensor(BASE_SIZE))
            target = batch[keys.TARGET_PIXEL]
            finite = torch.isfinite(target).all(dim=1)
            distance = (pixels[finite] - target[finite]).norm(dim=1)
            if len(distance):
                self.log("val/window_target_distance_px", distance.mean(), batch_size=len(distance))
        return loss

    def configure_optimizers(self):
        controller = torch.optim.SGD(self.net.controller.parameters(), lr=self.lr)
        locate = torch.optim.SGD(
            self.net.locate.parameters(), lr=self.localisation_lr,
            momentum=LOCALISATION_MOMENTUM, weight_decay=LOCALISATION_WEIGHT_DECAY,
        )  # fmt: skip
        guide = torch.optim.Adam(self.net.locate.regressor.parameters(), lr=GUIDE_LR)
        plateaus = [
            torch.optim.lr_scheduler.ReduceLROnPlateau(
                optimiser, factor=PLATEAU_FACTOR, patience=PLATEAU_PATIENCE
            )
            for optimiser in (controller, locate)
        ]
        return [controller, locate, guide], plateaus

    # --- policy -------------------------------------------------------------------------
    def window(self, observation: dict[str, Any]) -> np.ndarray:
        return stn_window(self, self.net, observation)


@torch.no_grad()
def stn_window(policy: BasePolicy, net: STNPolicyNet, observation: dict[str, Any]) -> np.ndarray:
    """The window ``(x0, y0, x1, y1)`` ``net`` places on an observation, in its image's
    pixels: the localisation network runs on the raw frame (no privileged input)."""
    images = policy._observation_batch(observation)[keys.INPUT]
    height, width = np.asarray(observation[keys.IMAGE]).shape[:2]
    with torch.autocast(images.device.type, enabled=False):
        return net.box(images, (width, height)).numpy()


class RetrainedSTNPolicy(BasePolicy):
    """The retraining stage "R" of MetaSTN (thesis chapter 8; original code section 4): the
    spatial transformer of a trained MetaSTN checkpoint (its localisation network and final
    scale) with a fresh controller, all trained end to end by behavioural cloning (Adam 1e-4,
    the 80/10/10 split of :class:`datamodules.demonstrations.DemonstrationDataModule`).

    Args:
        stn_checkpoint: a ``MetaSTNPolicy`` checkpoint.
        lr: Adam learning rate (original code: 1e-4).
        stn: the MetaSTN's hyperparameters, recorded from ``stn_checkpoint``; a checkpoint
            carries them with the transformer's weights and is rebuilt from them without the
            MetaSTN's file (not a setting for configs).
    """

    def __init__(
        self, stn_checkpoint: str | None = None, lr: float = LEARNING_RATE, stn: dict | None = None
    ):
        super().__init__(lr)
        self.save_hyperparameters()
        if stn is None and stn_checkpoint is None:
            raise ValueError("the retraining stage needs model.stn_checkpoint (a MetaSTN's)")
        if stn is None:  # read the file, and keep what rebuilds the MetaSTN without it
            checkpoint = read_checkpoint(stn_checkpoint, option="model.stn_checkpoint")
            meta = policy_from_checkpoint(checkpoint, MetaSTNPolicy)
            stn = {**init_kwargs(checkpoint), "dsae": meta.dsae_architecture}
        else:  # its weights come with this policy's state_dict
            meta = MetaSTNPolicy(**stn)
        self.hparams["stn"] = stn
        self.net = meta.net.requires_grad_(True)
        self.net.current_scale.fill_(meta.scale)  # annealed or not, the final scale
        width, height = self.net.transformer.width, self.net.transformer.height
        self.net.controller = ConvPolicyNet(STN_INPUT.channels, width, height)
        self.input_spec = STN_INPUT

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(batch[keys.INPUT])[0]

    def window(self, observation: dict[str, Any]) -> np.ndarray:
        return stn_window(self, self.net, observation)
