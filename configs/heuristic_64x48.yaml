# Heuristic crop location (thesis chapter 6): the CoordConv 64x48 crop net with its window
# centred on one keypoint of a frozen DSAE instead of the simulator's target pixel. Choose the
# keypoint with `lit-attention sweep feature-index`, then
#   lit-attention fit --config configs/heuristic_64x48.yaml \
#       --model.dsae_checkpoint DSAE.ckpt --model.feature_index N
# Data, trainer and callbacks not named here: configs/base.yaml.
model:
  class_path: lit_attention.models.heuristic_crop.HeuristicCropPolicy
  init_args:
    dsae_checkpoint: runs/dsae/version_0/checkpoints/last.ckpt
    feature_index: 0
    window_width: 64
    window_height: 48
    encoding: coord
trainer:
  max_epochs: 200  # each keypoint's crop net: up to 200 epochs (original code section 4)
  logger:
    init_args:
      name: heuristic_64x48
