# Recurrent full image 128x96 (thesis section 7.3.1, table 7.1: 860K parameters): the
# chapter 5 CNN, LSTM 64 on its 2,240 features, MLP 64-64-6 on [features, h].
# Adam 1e-4, batches of 16 whole demonstrations, up to 300 epochs, early stopping on val/loss
# with patience 10 (original code section 4). Other settings: configs/base.yaml.
model:
  class_path: lit_attention.models.recurrent.RecurrentBaseline
  init_args:
    input: full
data:
  class_path: datamodules.sequences.SequenceDataModule
  init_args:
    batch_size: 16
trainer:
  max_epochs: 300
  logger:
    init_args:
      name: recurrent_full_128x96
