# Quickstart: generate a small Scene 1 dataset if it is missing (100 demonstrations, 30 test
# trajectories), train the CoordConv 32x24 hard-attention controller with closed-loop rollouts
# on validation episodes after every epoch, then evaluate the best checkpoint on every test
# trajectory and print its success rate. A few minutes on a 2-core CPU.
#   lit-attention fit --config configs/quickstart.yaml
# Data, trainer and callbacks not named here: configs/base.yaml.
model:
  class_path: lit_attention.models.hard_attention.HardAttentionPolicy
  init_args:
    window_width: 32
    window_height: 24
    encoding: coord
data:
  init_args:
    root: data/quickstart-scene1
    demos: 100
    test_trajectories: 30
trainer:
  max_epochs: 40
  logger:
    init_args:
      name: quickstart
