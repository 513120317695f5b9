# Recurrent Soft Mask attention (thesis section 7.2, table 7.1: 3.691M parameters): as
# Soft Context with d = 85 and a sigmoid mask over the 8x12 locations; the LSTM and the MLP
# read all 85 x 96 masked features.
# Adam 1e-4, batches of 16 whole demonstrations, up to 300 epochs, early stopping on val/loss
# with patience 10 (original code section 4). Other settings: configs/base.yaml.
model:
  class_path: lit_attention.models.soft_attention.SoftAttentionPolicy
  init_args:
    mode: mask
data:
  class_path: datamodules.sequences.SequenceDataModule
  init_args:
    batch_size: 16
trainer:
  max_epochs: 300
  logger:
    init_args:
      name: soft_mask
