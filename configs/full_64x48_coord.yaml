# Full image network + Coord (64x48) (thesis table 5.1).
# Data, trainer and callbacks: configs/base.yaml.
model:
  class_path: lit_attention.models.baselines.FullImagePolicy
  init_args:
    width: 64
    height: 48
    coord: true
trainer:
  logger:
    init_args:
      name: full_64x48_coord
