"""LightningModules, one family per file: the policies on :class:`BasePolicy`, and the deep
spatial autoencoder (a representation learner, not a policy)."""

from lit_attention.models.base import BasePolicy
from lit_attention.models.baselines import FullImagePolicy, RelativeBaseline
from lit_attention.models.dsae import DeepSpatialAutoencoder
from lit_attention.models.hard_attention import HardAttentionPolicy

__all__ = [
    "BasePolicy",
    "DeepSpatialAutoencoder",
    "FullImagePolicy",
    "HardAttentionPolicy",
    "RelativeBaseline",
]
