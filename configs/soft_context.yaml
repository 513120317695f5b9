# Recurrent Soft Context attention (thesis chapter 7, table 7.1): CNN 5 s2 (64), 7 s2 (64),
# 5 s2 (512) on the CoordConv 128x96 image, additive attention from the LSTM's previous state,
# softmax over the 8x12 locations, LSTM 512 on the weighted mean of the features, MLP 64-64-6;
# 3.694M parameters.
# Adam 1e-4, batches of 16 whole demonstrations, up to 300 epochs, early stopping on val/loss
# with patience 10 (original code section 4). Other settings: configs/base.yaml.
model:
  class_path: lit_attention.models.soft_attention.SoftAttentionPolicy
  init_args:
    mode: context
data:
  class_path: datamodules.sequences.SequenceDataModule
  init_args:
    batch_size: 16
trainer:
  max_epochs: 300
  logger:
    init_args:
      name: soft_context
