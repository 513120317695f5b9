# Full image network + Coord (32x24) (thesis table 5.1).
# Data, trainer and callbacks: configs/base.yaml.
model:
  class_path: lit_attention.models.baselines.FullImagePolicy
  init_args:
    width: 32
    height: 24
    coord: true
trainer:
  logger:
    init_args:
      name: full_32x24_coord
