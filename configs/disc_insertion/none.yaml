# Disc insertion with the Panda's wrist camera (thesis section 9.3), demonstrations without distractors:
# pass after any model config (a later --config wins), e.g.
#   lit-attention fit --config configs/attention_coord_64x48.yaml --config configs/disc_insertion/none.yaml
#   lit-attention reproduce --config configs/full_128x96.yaml --config configs/attention_coord_64x48.yaml \
#       --config configs/attention_coord_32x24.yaml --test-distractors none random --seeds 0 1 2 \
#       --out results/disc-none -- --config configs/disc_insertion/none.yaml \
#       --config configs/overrides/rollouts_after_fit_only.yaml
# (after `--`: as an --override it would name a row of its own, in no table), or table 9.5
# whole: lit-attention reproduce --plan configs/plans/thesis.yaml --only 9.5
# The dataset is generated on first use (39 demonstrations, about 1,290 frames: original code
# section 2) or by lit-attention generate --task disc-insertion --distractors none --demos 39 --out data/disc-none.
data:
  init_args:
    root: data/disc-none
    task_kind: disc-insertion
    scene: disc_insertion
    distractors: none
