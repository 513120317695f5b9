# Shared by every model config; LightningCLI reads it before the --config files (a model file
# holds its model and log name, a few also their epochs, DataModule or callbacks). Training as
# in the original code: Adam 1e-4, batch 32, up to 250 epochs, early stopping on val/loss with
# patience 10, best-validation weights kept.
# Closed-loop rollouts on 10 validation episodes (seed 7) after every epoch (docs/performance.md);
# after fit the best checkpoint is evaluated on the test trajectories.
# Another scene: --data.root data/sceneK --data.scene sceneK.
seed_everything: 0
data:
  class_path: datamodules.demonstrations.DemonstrationDataModule
  init_args:
    root: data/scene1
    scene: scene1
    distractors: scene
    batch_size: 32
    train_fraction: 0.8
trainer:
  max_epochs: 250
  accelerator: auto
  devices: 1
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: runs
      default_hp_metric: false  # no placeholder hp_metric: the runs log their own figures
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
        every_n_epochs: 1
        episodes: 10
        workers: 2
