# MetaSTN (thesis chapter 8; table 8.1 row 1): a meta-learned window at scale 0.5 (64x48)
# on the CoordConv 128x96 image, placed by the CNN localisation network, sampled with
# linearised multi-sampling. Manual optimisation: per epoch a plain pass of the controller
# (SGD 0.1) on D_train, then one second-order meta step of the localisation network (SGD
# 0.01, momentum 0.9, weight decay 1e-4) per (D_train, D_meta) batch pair; split 40/40/10
# (--data.split [0.6,0.3,0.1] for the thesis's), batch 32, up to 200 epochs,
# ReduceLROnPlateau x0.5 (patience 5) and early stopping (patience 15) on the held-out
# val/loss (original code section 4). The other rows of table 8.1 add a file of
# configs/meta/ after this one (docs/meta_stn.md); the retraining stage "R"
# is configs/meta_stn_retrained.yaml. Trainer settings not named here: configs/base.yaml.
model:
  class_path: lit_attention.models.meta_stn.MetaSTNPolicy
  init_args:
    scale: 0.5
    localisation: cnn
    sampler: linearised  # as in every 0.5 row of thesis table 8.1
data:
  class_path: datamodules.meta.MetaDataModule
  init_args:
    split: [0.4, 0.4, 0.1]
trainer:
  max_epochs: 200
  logger:
    init_args:
      name: meta_stn
  callbacks:
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: val/loss
        patience: 15
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss
        save_top_k: 1
        filename: best-{epoch}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        filename: last  # every epoch's weights: resume a killed fit from them
        save_top_k: 1
    - class_path: callbacks.rollout.RolloutEvaluation
      init_args:
        every_n_epochs: 1
        episodes: 10
        workers: 2
