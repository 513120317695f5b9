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
        save_last: true
        filename: best-{epoch}
    - class_path: callbacks.rollout.RolloutEvaluation
      init_args:
        every_n_epochs: 1000000  # never during training; fit still evaluates the best checkpoint
        workers: 2
