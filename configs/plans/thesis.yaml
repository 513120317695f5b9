# The whole reproduction: every cell of the thesis's tables 5.1, 5.2, 6.1-6.3, 7.1, 8.1 and
# 9.1-9.5 (9.6, the costs, is read off the same runs) and of our own (drift correction: DART
# levels, DAgger, closed-loop selection; random target placement; disc insertion).
#   lit-attention reproduce --plan configs/plans/thesis.yaml --dry-run     # what is missing, and its cost
#   lit-attention reproduce --plan configs/plans/thesis.yaml --only 9.5 --jobs 2
# Run from the checkout's root (datasets go to data/NAME, runs to results/plan/GROUP/). A cell
# (a group's config and seed) is run only where docs/records.jsonl and the plan's run folders
# hold no record of it under each of its test settings; the records are then appended and
# docs/results rendered anew.
#
# datasets: NAME -> the DataModule's data options (the generator's: `generate --help`), made
#   at data/NAME before any cell trains.
# groups: name (its run folder), tables (what --only selects), data, configs (CONFIG or
#   CONFIG+OVERRIDE, files in configs/), seeds (default 0 1 2), test (settings each best
#   checkpoint is tested under: dataset, none, scene, random; figures for a DSAE, which has
#   none), fit_args, train_fraction, overrides, needs (fit option -> the group whose
#   checkpoint it takes: the same seed's, else the first), where (model arguments its records
#   must have; "*": any value), model_class (match records by class instead of config name),
#   kind: dagger with dagger: {rounds, episodes, warm_start, beta}.
# Seeds: three, as the thesis's three replications, unless a comment says otherwise.

datasets:
  scene1: {scene: scene1, distractors: scene}
  scene1-random: {scene: scene1, distractors: random}
  scene2: {scene: scene2, distractors: scene}
  scene2-random: {scene: scene2, distractors: random}
  scene3: {scene: scene3, distractors: scene}
  scene3-random: {scene: scene3, distractors: random}
  scene4: {scene: scene4, distractors: scene}
  scene4-random: {scene: scene4, distractors: random}
  scene5: {scene: scene5, distractors: scene}
  scene5-random: {scene: scene5, distractors: random}
  scene1-dart02: {scene: scene1, distractors: scene, expert_noise: 0.2}
  scene1-dart04: {scene: scene1, distractors: scene, expert_noise: 0.4}
  scene1-dart06: {scene: scene1, distractors: scene, expert_noise: 0.6}
  scene1-placed: {scene: scene1, distractors: scene, target_placement: random}
  disc-none: {task_kind: disc-insertion, distractors: none, demos: 39}
  disc-random: {task_kind: disc-insertion, distractors: random, demos: 39}
  disc-none-dart04: {task_kind: disc-insertion, distractors: none, demos: 39, expert_noise: 0.4}

groups:
  # --- chapter 9: five scenes, trained without and with random distractors, tested both ways
  - &chapter9
    name: chapter9-scene1
    tables: ["9.1", "9.2"]
    data: scene1
    configs: [relative_baseline, full_128x96, attention_coord_64x48, attention_coord_32x24]
    test: [dataset, random]
    fit_args: &after_fit [--config, configs/overrides/rollouts_after_fit_only.yaml]
  - {<<: *chapter9, name: chapter9-scene2, data: scene2}
  - {<<: *chapter9, name: chapter9-scene3, data: scene3}
  - {<<: *chapter9, name: chapter9-scene4, data: scene4}
  - {<<: *chapter9, name: chapter9-scene5, data: scene5}
  - &chapter9_random
    <<: *chapter9
    name: chapter9-scene1-random
    tables: ["9.3", "9.4"]
    data: scene1-random
    test: [dataset, scene]
  - {<<: *chapter9_random, name: chapter9-scene2-random, data: scene2-random}
  - {<<: *chapter9_random, name: chapter9-scene3-random, data: scene3-random}
  - {<<: *chapter9_random, name: chapter9-scene4-random, data: scene4-random}
  - {<<: *chapter9_random, name: chapter9-scene5-random, data: scene5-random}
  # The DSAE each scene's keypoint controller stands on (trained on that scene's own data:
  # a controller on a DART-trained DSAE is a DART cell), then the controller.
  - &dsae
    name: dsae-scene1
    tables: ["6.2", "9.1", "9.2"]
    data: scene1
    configs: [dsae]
    seeds: [0]  # one DSAE per scene and training setting, as the thesis trained one
    test: [figures]
  - {<<: *dsae, name: dsae-scene2, data: scene2}
  - {<<: *dsae, name: dsae-scene3, data: scene3}
  - {<<: *dsae, name: dsae-scene4, data: scene4}
  - {<<: *dsae, name: dsae-scene5, data: scene5}
  - {<<: *dsae, name: dsae-scene1-random, data: scene1-random, tables: ["9.3", "9.4"]}
  - {<<: *dsae, name: dsae-scene2-random, data: scene2-random, tables: ["9.3", "9.4"]}
  - {<<: *dsae, name: dsae-scene3-random, data: scene3-random, tables: ["9.3", "9.4"]}
  - {<<: *dsae, name: dsae-scene4-random, data: scene4-random, tables: ["9.3", "9.4"]}
  - {<<: *dsae, name: dsae-scene5-random, data: scene5-random, tables: ["9.3", "9.4"]}
  - &keypoints
    name: keypoints-scene1
    tables: ["6.2", "9.1", "9.2"]
    data: scene1
    configs: [keypoint_controller]
    test: [dataset, random]
    fit_args: *after_fit
    needs: {model.dsae_checkpoint: dsae-scene1}
  - {<<: *keypoints, name: keypoints-scene2, data: scene2, tables: ["9.1", "9.2"], needs: {model.dsae_checkpoint: dsae-scene2}}
  - {<<: *keypoints, name: keypoints-scene3, data: scene3, tables: ["9.1", "9.2"], needs: {model.dsae_checkpoint: dsae-scene3}}
  - {<<: *keypoints, name: keypoints-scene4, data: scene4, tables: ["9.1", "9.2"], needs: {model.dsae_checkpoint: dsae-scene4}}
  - {<<: *keypoints, name: keypoints-scene5, data: scene5, tables: ["9.1", "9.2"], needs: {model.dsae_checkpoint: dsae-scene5}}
  - &keypoints_random
    <<: *keypoints
    name: keypoints-scene1-random
    tables: ["9.3", "9.4"]
    data: scene1-random
    test: [dataset, scene]
    needs: {model.dsae_checkpoint: dsae-scene1-random}
  - {<<: *keypoints_random, name: keypoints-scene2-random, data: scene2-random, needs: {model.dsae_checkpoint: dsae-scene2-random}}
  - {<<: *keypoints_random, name: keypoints-scene3-random, data: scene3-random, needs: {model.dsae_checkpoint: dsae-scene3-random}}
  - {<<: *keypoints_random, name: keypoints-scene4-random, data: scene4-random, needs: {model.dsae_checkpoint: dsae-scene4-random}}
  - {<<: *keypoints_random, name: keypoints-scene5-random, data: scene5-random, needs: {model.dsae_checkpoint: dsae-scene5-random}}

  # --- table 9.5: disc insertion, trained without and with random distractors, tested both ways
  - &disc
    name: disc-none
    tables: ["9.5"]
    data: disc-none
    configs: [attention_coord_32x24, attention_coord_64x48, full_128x96]
    test: [dataset, random]
    fit_args: *after_fit
  - {<<: *disc, name: disc-random, data: disc-random, test: [dataset, none]}
  - {<<: *dsae, name: dsae-disc-none, data: disc-none, tables: ["9.5"]}
  - {<<: *dsae, name: dsae-disc-random, data: disc-random, tables: ["9.5"]}
  - &disc_others  # the other rows at seed 0
    <<: *disc
    name: disc-none-others
    configs: [keypoint_controller]
    seeds: [0]
    needs: {model.dsae_checkpoint: dsae-disc-none}
  - {<<: *disc_others, name: disc-random-others, data: disc-random, test: [dataset, none], needs: {model.dsae_checkpoint: dsae-disc-random}}
  - {name: disc-none-soft-context, tables: ["9.5"], data: disc-none, configs: [soft_context], seeds: [0], test: [dataset, random]}
  - {name: disc-random-soft-context, tables: ["9.5"], data: disc-random, configs: [soft_context], seeds: [0], test: [dataset, none]}

  # --- table 5.1: Scene 1 by the fraction of the data trained on (5.2: the encodings)
  - &fractions
    name: fraction-80
    tables: ["5.1"]
    data: scene1
    train_fraction: 0.8
    configs: [relative_baseline, full_128x96, full_128x96_coord, full_64x48, full_64x48_coord,
              attention_v1_64x48, attention_v2_64x48, attention_coord_64x48, attention_tile_64x48,
              full_32x24, full_32x24_coord, attention_v1_32x24, attention_v2_32x24,
              attention_coord_32x24, attention_tile_32x24]
    fit_args: *after_fit
  - {<<: *fractions, name: fraction-40, train_fraction: 0.4}
  - {<<: *fractions, name: fraction-20, train_fraction: 0.2}
  - {<<: *fractions, name: fraction-15, train_fraction: 0.15}
  - {<<: *fractions, name: fraction-10, train_fraction: 0.1}
  - {<<: *fractions, name: fraction-05, train_fraction: 0.05}
  - &encodings
    <<: *fractions
    name: encodings-80
    tables: ["5.2"]
    configs: [attention_pe1_32x24, attention_pe2_32x24, attention_pe5_32x24]
  - {<<: *encodings, name: encodings-40, train_fraction: 0.4}
  - {<<: *encodings, name: encodings-20, train_fraction: 0.2}
  - {<<: *encodings, name: encodings-15, train_fraction: 0.15}
  - {<<: *encodings, name: encodings-10, train_fraction: 0.1}
  - {<<: *encodings, name: encodings-05, train_fraction: 0.05}

  # --- table 6.1: the DSAE's loss weightings (reconstruction, g_slow, target) by fraction
  - &weighting
    name: dsae-weighting-001-1-1-80
    tables: ["6.1"]
    data: scene1
    configs: [dsae]
    seeds: [0]
    test: [figures]
    model_class: lit_attention.models.dsae.DeepSpatialAutoencoder
    fit_args: [--model.keypoints, "16", --model.reconstruction_weight, "0.01", --model.slow_weight, "1", --model.action_weight, "1"]
    where: {reconstruction_weight: 0.01, slow_weight: 1.0, action_weight: 1.0}
  - {<<: *weighting, name: dsae-weighting-001-1-1-40, train_fraction: 0.4}
  - {<<: *weighting, name: dsae-weighting-001-1-1-20, train_fraction: 0.2}
  - &target_only
    <<: *weighting
    name: dsae-weighting-0-0-1-80
    fit_args: [--model.keypoints, "16", --model.reconstruction_weight, "0", --model.slow_weight, "0", --model.action_weight, "1"]
    where: {reconstruction_weight: 0.0, slow_weight: 0.0, action_weight: 1.0}
  - {<<: *target_only, name: dsae-weighting-0-0-1-40, train_fraction: 0.4}
  - {<<: *target_only, name: dsae-weighting-0-0-1-20, train_fraction: 0.2}
  - &target_slow
    <<: *weighting
    name: dsae-weighting-0-1-1-80
    fit_args: [--model.keypoints, "16", --model.reconstruction_weight, "0", --model.slow_weight, "1", --model.action_weight, "1"]
    where: {reconstruction_weight: 0.0, slow_weight: 1.0, action_weight: 1.0}
  - {<<: *target_slow, name: dsae-weighting-0-1-1-40, train_fraction: 0.4}
  - {<<: *target_slow, name: dsae-weighting-0-1-1-20, train_fraction: 0.2}
  - &mse_only
    <<: *weighting
    name: dsae-weighting-1-0-0-80
    fit_args: [--model.keypoints, "16", --model.reconstruction_weight, "1", --model.slow_weight, "0", --model.action_weight, "0"]
    where: {reconstruction_weight: 1.0, slow_weight: 0.0, action_weight: 0.0}
  - {<<: *mse_only, name: dsae-weighting-1-0-0-40, train_fraction: 0.4}
  - {<<: *mse_only, name: dsae-weighting-1-0-0-20, train_fraction: 0.2}
  - &mse_slow
    <<: *weighting
    name: dsae-weighting-1-1-0-80
    fit_args: [--model.keypoints, "16", --model.reconstruction_weight, "1", --model.slow_weight, "1", --model.action_weight, "0"]
    where: {reconstruction_weight: 1.0, slow_weight: 1.0, action_weight: 0.0}
  - {<<: *mse_slow, name: dsae-weighting-1-1-0-40, train_fraction: 0.4}
  - {<<: *mse_slow, name: dsae-weighting-1-1-0-20, train_fraction: 0.2}

  # --- table 6.3: the heuristic crop on the Scene 1 DSAE's keypoint 0 (the thesis chose its
  # keypoint by `sweep feature-index`; a cell on another keypoint is a row of its own)
  - {name: heuristic-scene1, tables: ["6.2"], data: scene1, configs: [heuristic_32x24], fit_args: *after_fit, needs: {model.dsae_checkpoint: dsae-scene1}}

  # --- table 7.1: recurrent controllers on Scene 1
  - name: recurrent-scene1
    tables: ["7.1"]
    data: scene1
    configs: [recurrent_relative, recurrent_full_128x96, recurrent_full_128x96_coord,
              recurrent_coord_32x24, soft_mask, soft_context]

  # --- table 8.1: MetaSTN after meta-learning (a) and retrained (b), Scene 1
  - &meta
    name: meta-stn-cnn-05
    tables: ["8.1"]
    data: scene1
    configs: [meta_stn]
    model_class: lit_attention.models.meta_stn.MetaSTNPolicy
    where: {localisation: cnn, anneal: false, scale: 0.5, sampler: linearised}
  - {<<: *meta, name: meta-stn-dsae-05, configs: [meta_stn+meta/dsae], needs: {model.dsae_checkpoint: dsae-scene1}, where: {localisation: dsae, guide_keypoint: null, anneal: false, scale: 0.5, sampler: linearised}}
  - {<<: *meta, name: meta-stn-guided-05, configs: [meta_stn+meta/dsae_guided], needs: {model.dsae_checkpoint: dsae-scene1}, where: {localisation: dsae, guide_keypoint: "*", anneal: false, scale: 0.5, sampler: linearised}}
  - {<<: *meta, name: meta-stn-anneal-05, configs: [meta_stn+meta/dsae_anneal], needs: {model.dsae_checkpoint: dsae-scene1}, where: {localisation: dsae, guide_keypoint: null, anneal: true, scale: 0.5, sampler: linearised}}
  - &retrained
    name: meta-stn-guided-05-retrained
    tables: ["8.1"]
    data: scene1
    configs: [meta_stn_retrained]
    model_class: lit_attention.models.meta_stn.RetrainedSTNPolicy
    needs: {model.stn_checkpoint: meta-stn-guided-05}
    where: {stn.localisation: dsae, stn.guide_keypoint: "*", stn.anneal: false, stn.scale: 0.5, stn.sampler: linearised}
  - {<<: *retrained, name: meta-stn-cnn-05-retrained, needs: {model.stn_checkpoint: meta-stn-cnn-05}, where: {stn.localisation: cnn, stn.anneal: false, stn.scale: 0.5, stn.sampler: linearised}}

  # --- our own: drift correction on Scene 1 (docs/drift_correction.md). The DART level of
  # each family is chosen on the validation episodes across 0.2 / 0.4 / 0.6.
  # Each run is also tested on the validation episodes (seed 7, 50): report's
  # docs/results/dart_choice.md picks each family's level from those alone, and the DAgger
  # groups below start from the level it picks (tests/test_plan.py holds them to it).
  - &dart
    name: dart02-coord32
    tables: [drift]
    data: scene1-dart02
    configs: [attention_coord_32x24]
    test: [dataset, validation]
    fit_args: *after_fit
  - {<<: *dart, name: dart04-coord32, data: scene1-dart04}
  - {<<: *dart, name: dart06-coord32, data: scene1-dart06}
  - {<<: *dart, name: dart02-coord64, configs: [attention_coord_64x48]}
  - {<<: *dart, name: dart04-coord64, configs: [attention_coord_64x48], data: scene1-dart04}
  - {<<: *dart, name: dart06-coord64, configs: [attention_coord_64x48], data: scene1-dart06}
  - {<<: *dart, name: dart02-full, configs: [full_128x96]}
  - {<<: *dart, name: dart04-full, configs: [full_128x96], data: scene1-dart04}
  - {<<: *dart, name: dart06-full, configs: [full_128x96], data: scene1-dart06}
  - {<<: *dsae, name: dsae-dart02, tables: [drift], data: scene1-dart02}
  - {<<: *dsae, name: dsae-dart04, tables: [drift], data: scene1-dart04}
  - {<<: *dsae, name: dsae-dart06, tables: [drift], data: scene1-dart06}
  - {<<: *keypoints, name: keypoints-dart02, tables: [drift], data: scene1-dart02, test: [dataset, validation], needs: {model.dsae_checkpoint: dsae-dart02}}
  - {<<: *keypoints, name: keypoints-dart04, tables: [drift], data: scene1-dart04, test: [dataset, validation], needs: {model.dsae_checkpoint: dsae-dart04}}
  - {<<: *keypoints, name: keypoints-dart06, tables: [drift], data: scene1-dart06, test: [dataset, validation], needs: {model.dsae_checkpoint: dsae-dart06}}
  - &dart_soft
    name: soft-context-dart02
    tables: [drift]
    data: scene1-dart02
    configs: [soft_context]
    test: [dataset, validation]
  - {<<: *dart_soft, name: soft-context-dart04, data: scene1-dart04}
  - {<<: *dart_soft, name: soft-context-dart06, data: scene1-dart06}
  - name: dart04-select-on-rollouts  # closed-loop checkpoint selection, on validation episodes
    tables: [drift]
    data: scene1-dart04
    configs: [full_128x96, attention_coord_64x48, attention_coord_32x24]
    overrides: [overrides/select_on_rollouts]
  # DAgger starts from the level validation chose (dart_choice.md): DART 0.6 for CoordConv
  # 32x24; DART 0.4 for the others until their validation runs are in.
  - &dagger
    name: dagger-dart06-warm-coord32
    tables: [drift]
    kind: dagger
    data: scene1-dart06
    configs: [attention_coord_32x24+overrides/rollouts_after_fit_only]
    dagger: {rounds: 4, episodes: 40, warm_start: true}
  - <<: *dagger
    name: dagger-dart04-warm
    data: scene1-dart04
    configs: [attention_coord_64x48+overrides/rollouts_after_fit_only,
              full_128x96+overrides/rollouts_after_fit_only]
  - <<: *dagger
    name: dagger-disc-dart04-warm
    tables: [drift, disc]
    data: disc-none-dart04
    configs: [attention_coord_32x24+overrides/rollouts_after_fit_only,
              attention_coord_64x48+overrides/rollouts_after_fit_only,
              full_128x96+overrides/rollouts_after_fit_only]
  - {<<: *dart, name: disc-dart04, tables: [drift, disc], data: disc-none-dart04, configs: [attention_coord_32x24, attention_coord_64x48, full_128x96]}

  # --- our own: the target placed anew in every episode (docs/task.md)
  - name: placement-random
    tables: [placement]
    data: scene1-placed
    configs: [full_128x96, attention_coord_64x48, attention_coord_32x24]
    fit_args: *after_fit
