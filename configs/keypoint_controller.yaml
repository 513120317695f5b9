# Keypoint controller (thesis chapter 6): MLP 128 -> 64 -> 64 -> 6 on the 64 keypoints of a
# frozen deep spatial autoencoder, Adam 1e-3, up to 200 epochs, early stopping on val/loss with
# patience 10 (original code section 4). Train the DSAE first (configs/dsae.yaml), then
#   lit-attention fit --config configs/keypoint_controller.yaml \
#       --model.dsae_checkpoint runs/dsae/version_0/checkpoints/best-epoch=N.ckpt
# The keypoints of every cached frame are computed once and cached in DATA/features/. In
# rollouts the controller runs the DSAE on the raw frame: no privileged input.
# Data, trainer and callbacks not named here: configs/base.yaml.
model:
  class_path: lit_attention.models.keypoints.KeypointPolicy
  init_args:
    dsae_checkpoint: runs/dsae/version_0/checkpoints/last.ckpt
trainer:
  max_epochs: 200
  logger:
    init_args:
      name: keypoint_controller
