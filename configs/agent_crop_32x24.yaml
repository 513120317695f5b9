# The crop controller on the RL cropping agent's windows (thesis chapter 8): the CoordConv
# 32x24 crop net with its window placed, frame by frame, by an agent `lit-attention rl-crop`
# trained (here on a DSAE's keypoints; leave dsae_checkpoint null for an image agent):
#   lit-attention rl-crop --algo sac --dsae-checkpoint DSAE.ckpt --out runs/rl_sac
#   lit-attention fit --config configs/agent_crop_32x24.yaml \
#       --model.agent runs/rl_sac/agent.zip --model.algo sac --model.dsae_checkpoint DSAE.ckpt
# Data, trainer and callbacks not named here: configs/base.yaml.
model:
  class_path: lit_attention.models.agent_crop.AgentCropPolicy
  init_args:
    agent: runs/rl_sac/agent.zip
    algo: sac
    dsae_checkpoint: runs/dsae/version_0/checkpoints/last.ckpt
    window_width: 32
    window_height: 24
    encoding: coord
trainer:
  logger:
    init_args:
      name: agent_crop_32x24
