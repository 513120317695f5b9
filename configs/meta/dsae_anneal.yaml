# MetaSTN + DSAE features + scale annealing (thesis table 8.1): the window scale shrinks from
# 1 as max(s, exp(-0.02 epoch)), fed to the regressor.
#   lit-attention fit --config configs/meta_stn.yaml --config configs/meta/dsae_anneal.yaml \
#       --model.dsae_checkpoint DSAE.ckpt
model:
  init_args:
    localisation: dsae
    dsae_checkpoint: runs/dsae/version_0/checkpoints/last.ckpt
    anneal: true
trainer:
  logger:
    init_args:
      name: meta_stn_dsae_anneal
