# Quickstart: generate a small Scene 1 dataset if it is missing (100 demonstrations, 30 test
# trajectories), train the CoordConv 32x24 hard-attention controller with closed-loop rollouts
# every 5 epochs, then evaluate the best checkpoint on every test trajectory and print its
# success rate. A few minutes on a 2-core CPU.
#   lit-attention fit --config configs/quickstart.yaml
seed_everything: 0
model:
  class_path: lit_attention.models.hard_attention.HardAttentionPolicy
  init_args:
    window_width: 32
    window_height: 24
    encoding: coord
data:
  class_path: datamodules.demonstrations.DemonstrationDataModule
  init_args:
    root: data/quickstart-scene1
    scene: scene1
    distractors: scene
    demos: 100
    test_trajectories: 30
    batch_size: 32
    train_fraction: 0.8
    workers: 2
trainer:
  max_epochs: 40
  accelerator: auto
  devices: 1
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: runs
      name: quickstart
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
    - class_path: callbacks.rollout.RolloutEvaluation
      init_args:
        every_n_epochs: 5
        workers: 2
