"""LightningModules, one family per file, all on :class:`BasePolicy`."""

from lit_attention.models.base import BasePolicy
from lit_attention.models.baselines import FullImagePolicy, RelativeBaseline
from lit_attention.models.hard_attention import HardAttentionPolicy

__all__ = ["BasePolicy", "FullImagePolicy", "HardAttentionPolicy", "RelativeBaseline"]
