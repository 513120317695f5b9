# Hard attention, Coord encoding, 32x24 window (thesis table 5.1).
# Training as in the original code: Adam 1e-4, batch 32, up to 250 epochs, early stopping on
# val/loss with patience 10, best-validation weights kept; closed-loop rollouts every 5 epochs.
# Another scene: --data.root data/sceneK --data.scene sceneK.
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
      name: attention_coord_32x24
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
