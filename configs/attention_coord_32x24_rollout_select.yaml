# Hard attention, CoordConv encoding, 32x24 window, selected on closed-loop success instead of
# validation loss (beyond the thesis). On Scene 1 the validation MSE bottoms out after a few
# epochs while closed-loop success keeps rising, so this config rolls out every epoch on 50
# validation episodes (seed 7, never the test trajectories), keeps the checkpoint with the
# best val_rollout/success_rate, and stops when val/loss has not improved for 30 epochs. The
# final evaluation after fit uses the dataset's test trajectories as usual.
# Data and trainer not named here: configs/base.yaml.
model:
  class_path: lit_attention.models.hard_attention.HardAttentionPolicy
  init_args:
    window_width: 32
    window_height: 24
    encoding: coord
trainer:
  max_epochs: 80
  logger:
    init_args:
      name: attention_coord_32x24_rollout_select
  callbacks:
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: val/loss
        patience: 30
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val_rollout/success_rate
        mode: max
        save_top_k: 1
        filename: best-{epoch}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: last  # every epoch's weights: resume a killed fit from them
        save_top_k: 1  # (Lightning's save_last only follows a new best checkpoint)
    - class_path: callbacks.rollout.RolloutEvaluation
      init_args:
        every_n_epochs: 1
        episodes: 50
        workers: 2
        log_media: false
