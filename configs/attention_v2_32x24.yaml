# Hard attention, V2 encoding, 32x24 window (thesis table 5.1).
# Data, trainer and callbacks: configs/base.yaml.
model:
  class_path: lit_attention.models.hard_attention.HardAttentionPolicy
  init_args:
    window_width: 32
    window_height: 24
    encoding: v2
trainer:
  logger:
    init_args:
      name: attention_v2_32x24
