# Today's default visual BC encoder (robomimic, LeRobot) on the full 128x96 image: a ResNet-18
# trunk trained from scratch, a spatial softmax of 32 keypoints and the MLP (beyond the
# thesis). Data, trainer and callbacks: configs/base.yaml.
model:
  class_path: lit_attention.models.baselines.ResNetSpatialSoftmaxPolicy
  init_args:
    width: 128
    height: 96
    coord: false
    keypoints: 32
trainer:
  logger:
    init_args:
      name: resnet18_spatial_softmax
