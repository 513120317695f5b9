# Recurrent CoordConv attention 32x24 (thesis section 7.3.1, table 7.1: 132K parameters):
# the chapter 5 CNN on the CoordConv 32x24 crop around the target pixel, LSTM 16 on its 32
# features, MLP 64-64-6 on [features, h].
# Adam 1e-4, batches of 16 whole demonstrations, up to 300 epochs, early stopping on val/loss
# with patience 10 (original code section 4). Other settings: configs/base.yaml.
model:
  class_path: lit_attention.models.recurrent.RecurrentBaseline
  init_args:
    input: crop
data:
  class_path: datamodules.sequences.SequenceDataModule
  init_args:
    batch_size: 16
trainer:
  max_epochs: 300
  logger:
    init_args:
      name: recurrent_coord_32x24
