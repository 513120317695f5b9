# MetaSTN + DSAE features + guided initialisation (thesis table 8.1): 10 epochs of Adam 1e-3
# put the window on the chosen keypoint (the feature-index sweep's) before meta-learning.
#   lit-attention fit --config configs/meta_stn.yaml --config configs/meta/dsae_guided.yaml \
#       --model.dsae_checkpoint DSAE.ckpt --model.guide_keypoint N
model:
  init_args:
    localisation: dsae
    dsae_checkpoint: runs/dsae/version_0/checkpoints/last.ckpt
    guide_keypoint: 0
    guide_epochs: 10
trainer:
  logger:
    init_args:
      name: meta_stn_dsae_guided
