# Hard attention, positional encoding L=5, 32x24 window (thesis table 5.2).
# Data, trainer and callbacks: configs/base.yaml.
model:
  class_path: lit_attention.models.hard_attention.HardAttentionPolicy
  init_args:
    window_width: 32
    window_height: 24
    encoding: pe
    pe_levels: 5
trainer:
  logger:
    init_args:
      name: attention_pe5_32x24
