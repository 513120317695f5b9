# Deep spatial autoencoder, 64 keypoints, loss weights (reconstruction 0, g_slow 1, action 1):
# thesis chapter 6, the final weights of the original code. Adam 1e-3, batches of whole
# demonstrations up to 64 frames, up to 300 epochs, early stopping on val/loss with patience
# 10 (original code section 4). Not a policy: no rollouts; val/keypoint_min_distance_px is
# the metric of thesis table 6.1. Data and trainer not named here: configs/base.yaml.
# Deviation (docs/task.md, "Where we deviate from the thesis"): the learnt soft-argmax temperature starts at 0.1,
# not 1; from 1 the softmax over the 53x37 maps stays nearly uniform and no keypoint tracks
# the target on our scenes. Thesis table 6.1 used 16 keypoints: --model.keypoints 16.
model:
  class_path: lit_attention.models.dsae.DeepSpatialAutoencoder
  init_args:
    keypoints: 64
    reconstruction_weight: 0.0
    slow_weight: 1.0
    action_weight: 1.0
    temperature: 0.1
data:
  init_args:
    batch_size: 64
    batch_by_demo: true
trainer:
  max_epochs: 300
  logger:
    init_args:
      name: dsae
  callbacks:
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: val/loss
        patience: 10
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss
        save_top_k: 1
        filename: best-{epoch}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: last  # every epoch's weights: resume a killed fit from them
        save_top_k: 1  # (Lightning's save_last only follows a new best checkpoint)
    - class_path: callbacks.keypoints.KeypointTracks
      init_args:
        shown: 3
