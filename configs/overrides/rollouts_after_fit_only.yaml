# Override for reproductions under the thesis protocol (early stopping and the checkpoint on
# val/loss): the rollouts during training only log, so skip them and evaluate the best
# checkpoint once after fit. Pass it after the model's config:
#   lit-attention fit --config configs/attention_coord_32x24.yaml \
#       --config configs/overrides/rollouts_after_fit_only.yaml
trainer:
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
    - class_path: callbacks.rollout.RolloutEvaluation
      init_args:
        every_n_epochs: 1000000  # never during training; fit still evaluates the best checkpoint
        workers: 2
