# Hard attention, Coord encoding, 64x48 window (thesis table 5.1).
# Data, trainer and callbacks: configs/base.yaml.
model:
  class_path: lit_attention.models.hard_attention.HardAttentionPolicy
  init_args:
    window_width: 64
    window_height: 48
    encoding: coord
trainer:
  logger:
    init_args:
      name: attention_coord_64x48
