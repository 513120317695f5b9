# Full image network (128x96) (thesis table 5.1).
# Data, trainer and callbacks: configs/base.yaml.
model:
  class_path: lit_attention.models.baselines.FullImagePolicy
  init_args:
    width: 128
    height: 96
    coord: false
trainer:
  logger:
    init_args:
      name: full_128x96
