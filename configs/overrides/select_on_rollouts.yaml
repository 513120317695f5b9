# Override for closed-loop selection (beyond the thesis): roll out 50 validation episodes
# (seed 7, never the test trajectories) after every epoch, keep the checkpoint with the best
# val_rollout/success_rate instead of the best val/loss, and stop when val/loss has not
# improved for 30 epochs (up to 80). On Scene 1 the validation MSE bottoms out after a few
# epochs while closed-loop success keeps rising. `report` puts such a run in its model's
# "kept on validation rollouts" row. Pass it after the model's config:
#   lit-attention fit --config configs/attention_coord_32x24.yaml \
#       --config configs/overrides/select_on_rollouts.yaml
# or `lit-attention reproduce --config ... --override configs/overrides/select_on_rollouts.yaml`.
# The final evaluation after fit uses the dataset's test trajectories as usual. It sets 80
# epochs, the schedule first measured with the 32x24 crop; after a config with a longer one of
# its own (the recurrent and soft attention configs, keypoint_controller, meta_stn_retrained)
# pass --trainer.max_epochs after it.
trainer:
  max_epochs: 80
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
