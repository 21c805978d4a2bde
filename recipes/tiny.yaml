# checkpoints/tiny as one recipe: the data sets, final configs and warm-start chain of the shipped components
# (checkpoints/recipe.json records the longer hand chain that actually made them), simplified into stages of at
# most about 2.5 hours each on a 2-core CPU. Every seed and budget is here: TRAIN seeds for training data,
# VALID seeds for validation; data stages name their first seed as an offset into their split.
name: tiny
description: the ten shipped tiny components (checkpoints/tiny), rebuilt from seeds
stages:
  # ---------------------------------------------------------------- logical world models (CoT traces)
  - {name: traces, kind: traces, problems: 3000, split: train, state_dropout: 0.15}
  - {name: traces-valid, kind: traces, problems: 200, split: valid}
  - {name: lwm, kind: train, component: lwm, preset: tiny, steps: 4700, seed: 0, data: [traces],
     val_data: traces-valid, set: {prompt_missing: true}}
  - {name: lwm-language, kind: train, component: lwm, preset: tiny, steps: 1400, seed: 0, data: [traces],
     val_data: traces-valid, set: {style: language, prompt_missing: false, warmup_steps: 50}}

  # ---------------------------------------------------------------- demonstrations (scripted expert)
  - {name: short200, kind: demonstrations, tasks: short, episodes: 200, split: train, seed_offset: 0}
  - {name: short400, kind: demonstrations, tasks: short, episodes: 400, split: train, seed_offset: 0}
  - {name: short800, kind: demonstrations, tasks: short, episodes: 800, split: train, seed_offset: 0}
  - {name: loho200, kind: demonstrations, tasks: loho, episodes: 200, split: train, seed_offset: 0}
  - {name: loho-more400, kind: demonstrations, tasks: loho, episodes: 400, split: train, seed_offset: 200}
  # each episode demonstrates a random shortest plan, not always the reference one
  - {name: order-loho400, kind: demonstrations, tasks: loho, episodes: 400, split: train, seed_offset: 380000,
     plan_order: random}
  - {name: order-aim-loho300, kind: demonstrations, tasks: loho, episodes: 300, split: train, seed_offset: 390000,
     aim_error: 0.7, aim_height: [0, 1], plan_order: random}
  # off-target descents and their sideways corrections (logic.injected frames)
  - {name: aim800, kind: demonstrations, tasks: short, episodes: 800, split: train, seed_offset: 300000,
     aim_error: 0.7}
  - {name: aimn600, kind: demonstrations, tasks: short, episodes: 600, split: train, seed_offset: 360000,
     aim_error: 0.8, aim_offset: [0.008, 0.03], aim_height: [0, 0.25]}
  - {name: valid60, kind: demonstrations, tasks: short, episodes: 60, split: valid, seed_offset: 0}
  - {name: loho-valid25, kind: demonstrations, tasks: loho, episodes: 25, split: valid, seed_offset: 0}

  # ---------------------------------------------------------------- encoder phi and what reads its features
  - {name: encoder, kind: train, component: encoder, preset: tiny, steps: 1000, seed: 0, data: [short200]}
  - {name: short200-phi, kind: features, data: short200, encoder: encoder}
  - {name: loho200-phi, kind: features, data: loho200, encoder: encoder}
  - {name: loho-more400-phi, kind: features, data: loho-more400, encoder: encoder}
  - {name: loho-valid25-phi, kind: features, data: loho-valid25, encoder: encoder}
  - {name: state, kind: train, component: state, preset: tiny, steps: 4000, seed: 0,
     data: [short200-phi, loho200-phi], val_data: loho-valid25-phi}
  - {name: vwm, kind: train, component: vwm, preset: tiny, steps: 8000, seed: 0,
     data: [short200-phi, loho200-phi, loho-more400-phi], val_data: loho-valid25-phi}
  - {name: vwm-pixel, kind: train, component: vwm-pixel, preset: tiny, steps: 1200, seed: 0, data: [short200]}

  # ---------------------------------------------------------------- guided policies
  # A logic-guided base policy on the plain demonstrations (the skills every variant starts from).
  - {name: vla-logic-base, kind: train, component: vla, variant: logic, preset: tiny, steps: 12000, seed: 0,
     data: [short800, loho200], val_data: valid60, checkpoint_every: 500,
     set: {batch_size: 32, warmup_steps: 100}}
  # DAgger: the expert's takeovers from the base policy's own grasps, and (policy_prefix) from the states the
  # runtime hands over after a put-in / place / close.
  - {name: recovery, kind: recovery, policy: vla-logic-base, episodes: 600, seed_offset: 500000}
  - {name: recovery-prefix, kind: recovery, policy: vla-logic-base, episodes: 360, seed_offset: 950000,
     policy_prefix: true}
  # The shipped logic-guided policy's data and options.
  - {name: vla-logic, kind: train, component: vla, variant: logic, preset: tiny, steps: 8000, seed: 0,
     data: [order-loho400, order-aim-loho300, aim800, aimn600, short400, recovery, recovery-prefix],
     val_data: valid60, checkpoint_every: 500, init_from: [{stage: vla-logic-base}],
     set: {batch_size: 32, warmup_steps: 50, lr: 2.0e-4, lead_in_frames: 30, shift_pixels: [4, 0],
           skip_injected: true, command_input: true, triangulate_target: true, correction_weight: 4.0,
           correction_frames: 20, primitive_weights: {"close-drawer drawer_1": 1.5}}}
  # The H-WM policy's goal expert, learnt on top of the logic-guided policy.
  - {name: vla-hwm-goal, kind: train, component: vla, variant: hwm, preset: tiny, steps: 6000, seed: 0,
     data: [order-loho400, order-aim-loho300, aim800, aimn600, short400, recovery, recovery-prefix],
     val_data: valid60, encoder: encoder, checkpoint_every: 500, init_from: [{stage: vla-logic}],
     set: {batch_size: 32, warmup_steps: 50, lr: 2.0e-4, lead_in_frames: 30, shift_pixels: [4, 0],
           skip_injected: true, command_input: true, triangulate_target: true, correction_weight: 4.0,
           correction_frames: 20, primitive_weights: {"close-drawer drawer_1": 1.5}}}
  # The logic-guided policy's own failures on LoHo steps, for the last H-WM fine-tune (drawn 3x as often).
  - {name: recovery-loho, kind: recovery, policy: vla-logic, episodes: 440, seed_offset: 400000, policy_prefix: true,
     cases: [loho/t1:2, loho/t2:2, loho/t2:4, loho/t3:2, loho/t3:4, loho/t4:2, loho/t4:4, loho/t5:2, loho/t5:5,
             loho/t3:1, loho/t3:3, loho/t3:5, loho/t4:1, loho/t4:3, loho/t4:5, loho/t1:3, loho/t2:3, loho/t5:3,
             loho/t1:4, loho/t5:4, short/butter_out_of_basket:0, short/butter_out_of_basket:0]}
  - {name: recovery-loho-first, kind: recovery, policy: vla-logic, episodes: 100, seed_offset: 400500,
     cases: [loho/t1:0, loho/t2:0, loho/t3:0, loho/t4:0, loho/t5:0]}
  # The shipped H-WM policy: the goal expert of vla-hwm-goal, every other tensor of vla-logic (a rule, not a
  # hand merge), fine-tuned on the same mix plus the LoHo recovery episodes.
  - {name: vla-hwm, kind: train, component: vla, variant: hwm, preset: tiny, steps: 3000, seed: 0,
     data: [order-loho400, order-aim-loho300, aim800, aimn600, short400,
            recovery-loho, recovery-loho-first, recovery-loho, recovery-loho-first, recovery-loho, recovery-loho-first],
     val_data: valid60, encoder: encoder, checkpoint_every: 500,
     init_from: [{stage: vla-logic}, {stage: vla-hwm-goal, only: [goal., goal_proj., goal_pos]}],
     set: {batch_size: 32, warmup_steps: 50, lr: 1.0e-4, lead_in_frames: 30, shift_pixels: [4, 0],
           skip_injected: true, command_input: true, triangulate_target: true, correction_weight: 4.0,
           correction_frames: 20, primitive_weights: {"close-drawer drawer_1": 1.5}}}
  # The baselines start from the same skills (the base policy) with their own conditioning.
  - {name: vla-language, kind: train, component: vla, variant: language, preset: tiny, steps: 4000, seed: 0,
     data: [short800, loho200], val_data: valid60, checkpoint_every: 500, init_from: [{stage: vla-logic-base}],
     set: {batch_size: 32, warmup_steps: 50, lr: 2.0e-4}}
  - {name: vla-unguided, kind: train, component: vla, variant: unguided, preset: tiny, steps: 4000, seed: 0,
     data: [short800, loho200], val_data: valid60, checkpoint_every: 500, init_from: [{stage: vla-logic-base}],
     set: {batch_size: 32, warmup_steps: 50, lr: 2.0e-4}}

  # ---------------------------------------------------------------- the packaged folder (checkpoints/tiny)
  # The policies execute 2 of their 10 actions per chunk (trained with 5): chosen on VALID layouts.
  - name: checkpoints
    kind: package
    float16: true
    path: checkpoints/tiny
    components:
      lwm: lwm
      encoder: encoder
      state-estimator: state
      vwm: vwm
      vwm-pixel: vwm-pixel
      lwm-language: lwm-language
      vla-logic: {stage: vla-logic, set: {n_action_steps: 2}}
      vla-hwm: {stage: vla-hwm, set: {n_action_steps: 2}}
      vla-language: {stage: vla-language, set: {n_action_steps: 2}}
      vla-unguided: {stage: vla-unguided, set: {n_action_steps: 2}}

  # ---------------------------------------------------------------- a rebuild carried across runs
  # Every train stage's component, the intermediate ones (the base policy before DAgger, the goal expert's
  # pretraining) included, with their trained inference settings: what a stage-by-stage rebuild commits and reads
  # back (`--only ... rebuild --from FOLDER --partial`; docs/recipes.md). Not a folder to run the agent from.
  - name: rebuild
    kind: package
    float16: true
    path: checkpoints/tiny-rebuild
    components:
      lwm: lwm
      lwm-language: lwm-language
      encoder: encoder
      state-estimator: state
      vwm: vwm
      vwm-pixel: vwm-pixel
      vla-logic-base: vla-logic-base
      vla-logic: vla-logic
      vla-hwm-goal: vla-hwm-goal
      vla-hwm: vla-hwm
      vla-language: vla-language
      vla-unguided: vla-unguided
