# Scale 0.25 (a 32x24 window) for any MetaSTN config, passed after it (thesis table 8.1 rows
# 5-10; rows 7 and 9 also take --model.sampler bilinear):
#   lit-attention fit --config configs/meta_stn.yaml --config configs/meta/dsae_guided.yaml \
#       --config configs/meta/scale_025.yaml --model.dsae_checkpoint DSAE.ckpt --model.guide_keypoint N
model:
  init_args:
    scale: 0.25
