# MetaSTN "R" (thesis chapter 8): the spatial transformer of a trained MetaSTN with a fresh
# controller, the whole network trained end to end by behavioural cloning: Adam 1e-4, split
# 80/10/10, up to 150 epochs, early stopping with patience 10 (original code section 4).
#   lit-attention fit --config configs/meta_stn_retrained.yaml \
#       --model.stn_checkpoint runs/meta_stn/version_0/checkpoints/best-epoch=N.ckpt
# Data, trainer and callbacks not named here: configs/base.yaml.
model:
  class_path: lit_attention.models.meta_stn.RetrainedSTNPolicy
  init_args:
    stn_checkpoint: runs/meta_stn/version_0/checkpoints/last.ckpt
trainer:
  max_epochs: 150
  logger:
    init_args:
      name: meta_stn_retrained
