# Recurrent relative baseline (thesis section 7.3.1, table 7.1: 8K parameters): LSTM 16 on
# the privileged 6-d target pose, MLP 64-64-6 on [pose, h]. The thesis found it memorises
# the first action and never succeeds.
# Adam 1e-4, batches of 16 whole demonstrations, up to 300 epochs, early stopping on val/loss
# with patience 10 (original code section 4). Other settings: configs/base.yaml.
model:
  class_path: lit_attention.models.recurrent.RecurrentBaseline
  init_args:
    input: relative
data:
  class_path: datamodules.sequences.SequenceDataModule
  init_args:
    batch_size: 16
trainer:
  max_epochs: 300
  logger:
    init_args:
      name: recurrent_relative
