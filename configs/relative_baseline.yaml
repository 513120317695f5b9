# Relative baseline: MLP on the target pose in the camera frame (thesis table 5.1).
# Data, trainer and callbacks: configs/base.yaml.
model:
  class_path: lit_attention.models.baselines.RelativeBaseline
trainer:
  logger:
    init_args:
      name: relative_baseline
