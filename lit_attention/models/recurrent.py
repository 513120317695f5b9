"""``RecurrentBaseline``: the recurrent baselines of thesis section 7.3.1.

Each reads one input per frame, runs an LSTM over the frames of an episode and predicts the
action from the frame's features concatenated with the LSTM's hidden state (so it may ignore
the recurrence). Three inputs, as in thesis table 7.1:

- ``relative``: the privileged 6-d target pose (LSTM 16; the thesis found it memorises the
  first action and never succeeds);
- ``full``: the chapter 5 CNN on the 128x96 image, +/- CoordConv (LSTM 64 on 2,240 features);
- ``crop``: the chapter 5 CNN on the CoordConv 32x24 crop around the target pixel (LSTM 16).

Trained on whole demonstrations (``configs/recurrent_*.yaml``: a ``SequenceDataModule``).
"""

from __future__ import annotations

from typing import Literal

import torch

from lit_attention.models.base import LEARNING_RATE, RecurrentState, SequencePolicy
from lit_attention.nn.backbone import ConvEncoder
from lit_attention.nn.recurrent import (
    RECURRENT_BASELINE_HIDDEN,
    RECURRENT_CROP_HIDDEN,
    RECURRENT_FULL_HIDDEN,
    RecurrentHead,
    per_frame,
)
from lit_attention.preprocess import BASE_SIZE, InputSpec

RecurrentInput = Literal["relative", "full", "crop"]
DEFAULT_HIDDEN = {  # thesis table 7.1
    "relative": RECURRENT_BASELINE_HIDDEN,
    "full": RECURRENT_FULL_HIDDEN,
    "crop": RECURRENT_CROP_HIDDEN,
}
CROP_WINDOW = (32, 24)  # the recurrent CoordConv attention network's window (table 7.1)


class RecurrentBaseline(SequencePolicy):
    """LSTM over per-frame features, then the MLP ``64 -> 64 -> 6`` on ``[features, h]``.

    Args:
        input: ``relative`` (target pose), ``full`` (128x96 image) or ``crop`` (CoordConv
            32x24 window around the target pixel).
        coord: append the CoordConv maps to the full image (the crop always has them).
        hidden: LSTM width (``None``: thesis table 7.1's 16, 64 or 16).
        lr: Adam learning rate (original code: 1e-4).
        weight_decay: AdamW weight decay. align_weight: alignment loss.
        channels_last: keep the CNN in channels-last memory format (faster on the CPU).
    """

    def __init__(
        self,
        input: RecurrentInput = "full",
        coord: bool = False,
        hidden: int | None = None,
        lr: float = LEARNING_RATE,
        weight_decay: float = 0.0,
        align_weight: float = 0.0,
        channels_last: bool = True,
    ):
        super().__init__(lr, weight_decay, align_weight)
        if input not in DEFAULT_HIDDEN:
            raise ValueError(f"input {input!r} is not one of {', '.join(DEFAULT_HIDDEN)}")
        hidden = DEFAULT_HIDDEN[input] if hidden is None else hidden
        if hidden < 1:
            raise ValueError(f"hidden must be at least 1, got {hidden}")
        self.save_hyperparameters()
        if input == "relative":
            self.input_spec = InputSpec("relative")
            self.encoder = None
            features = 6
        else:
            size = BASE_SIZE if input == "full" else CROP_WINDOW
            self.input_spec = InputSpec("crop" if input == "crop" else "full", *size,
                                        coord=coord or input == "crop")  # fmt: skip
            self.encoder = ConvEncoder(self.input_spec.channels, *size,
                                       channels_last=channels_last)  # fmt: skip
            features = self.encoder.output_dim
        self.recurrent = RecurrentHead(features, hidden)

    def run(
        self, inputs: torch.Tensor, state: RecurrentState, mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, RecurrentState]:
        features = inputs if self.encoder is None else per_frame(self.encoder, inputs, mask)
        return self.recurrent(features, state)
