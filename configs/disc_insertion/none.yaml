# Disc insertion with the Panda's wrist camera (thesis section 9.3), demonstrations without distractors:
# pass after any model config (a later --config wins), e.g.
#   lit-attention fit --config configs/attention_coord_64x48.yaml --config configs/disc_insertion/none.yaml
#   lit-attention reproduce --config configs/full_128x96.yaml --config configs/attention_coord_64x48.yaml \
#       --config configs/attention_coord_32x24.yaml --override configs/disc_insertion/none.yaml \
#       --override configs/disc_insertion/random.yaml --test-distractors none random --seeds 0 1 2 \
#       --out results/disc_insertion -- --config configs/overrides/rollouts_after_fit_only.yaml
# The dataset is generated on first use (39 demonstrations, about 1,290 frames: original code
# section 2) or by lit-attention generate --task disc-insertion --distractors none --demos 39 --out data/disc-none.
data:
  init_args:
    root: data/disc-none
    task_kind: disc-insertion
    scene: disc_insertion
    distractors: none
