# MetaSTN + DSAE features (thesis table 8.1): the localisation network regresses the window
# from a pretrained 64-keypoint DSAE's keypoints, fine-tuned with it. After meta_stn.yaml:
#   lit-attention fit --config configs/meta_stn.yaml --config configs/meta/dsae.yaml \
#       --model.dsae_checkpoint DSAE.ckpt
model:
  init_args:
    localisation: dsae
    dsae_checkpoint: runs/dsae/version_0/checkpoints/last.ckpt
trainer:
  logger:
    init_args:
      name: meta_stn_dsae
