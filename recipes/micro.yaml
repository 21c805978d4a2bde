# The stages of recipes/tiny.yaml with micro presets and a handful of episodes: every stage kind runs end to
# end in a few minutes on a CPU (tests/training/test_recipe.py runs it). The models learn nothing useful.
name: micro
description: the tiny recipe's stages at micro scale (a test of the machinery, not a usable model)
stages:
  # -- logical world models: CoT traces (TRAIN seeds for training, VALID for validation)
  - {name: traces, kind: traces, problems: 40, split: train, max_steps: 6, state_dropout: 0.15}
  - {name: traces-valid, kind: traces, problems: 10, split: valid, max_steps: 6}
  - {name: lwm, kind: train, component: lwm, preset: micro, steps: 20, seed: 0, data: [traces],
     val_data: traces-valid}
  - {name: lwm-language, kind: train, component: lwm, preset: micro, steps: 10, seed: 0, data: [traces],
     set: {style: language, prompt_missing: false}}

  # -- demonstrations (TRAIN seeds; VALID seeds for validation)
  - {name: short, kind: demonstrations, tasks: short/alphabet_soup_in_basket, episodes: 2, split: train,
     seed_offset: 0}
  - {name: loho, kind: demonstrations, tasks: loho/t1, episodes: 1, split: train, seed_offset: 0}
  - {name: aim, kind: demonstrations, tasks: short/alphabet_soup_in_basket, episodes: 1, split: train,
     seed_offset: 300000, aim_error: 0.7, aim_height: [0, 1], plan_order: random}
  - {name: valid, kind: demonstrations, tasks: short/alphabet_soup_in_basket, episodes: 1, split: valid,
     seed_offset: 0}

  # -- the frozen encoder phi, its cached features, and what reads them
  - {name: encoder, kind: train, component: encoder, preset: micro, steps: 4, seed: 0, data: [short]}
  - {name: short-phi, kind: features, data: short, encoder: encoder}
  - {name: loho-phi, kind: features, data: loho, encoder: encoder}
  - {name: valid-phi, kind: features, data: valid, encoder: encoder}
  - {name: state, kind: train, component: state, preset: micro, steps: 10, seed: 0, data: [short-phi, loho-phi],
     val_data: valid-phi}
  - {name: vwm, kind: train, component: vwm, preset: micro, steps: 10, seed: 0, data: [short-phi, loho-phi],
     val_data: valid-phi}
  - {name: vwm-pixel, kind: train, component: vwm-pixel, preset: micro, steps: 4, seed: 0, data: [short]}

  # -- guided policies: a logic-guided base, one DAgger round, the final logic-guided policy, the H-WM policy
  # (goal expert trained from the logic policy, then merged by rule), and the baselines warm-started from the base
  - {name: vla-logic-base, kind: train, component: vla, variant: logic, preset: micro, steps: 6, seed: 0,
     data: [short, loho], val_data: valid}
  - {name: recovery, kind: recovery, policy: vla-logic-base, episodes: 1, seed_offset: 500000, policy_steps: 20}
  - {name: vla-logic, kind: train, component: vla, variant: logic, preset: micro, steps: 6, seed: 0,
     data: [short, loho, recovery, aim], val_data: valid, init_from: [{stage: vla-logic-base}],
     set: {lead_in_frames: 30, skip_injected: true, correction_weight: 4.0, command_input: true,
           triangulate_target: true, shift_pixels: [4, 0], primitive_weights: {"pick table": 1.5}}}
  - {name: vla-hwm-goal, kind: train, component: vla, variant: hwm, preset: micro, steps: 4, seed: 0,
     data: [short, loho], encoder: encoder, init_from: [{stage: vla-logic}],
     set: {lead_in_frames: 30, skip_injected: true, command_input: true, triangulate_target: true}}
  - {name: vla-hwm, kind: train, component: vla, variant: hwm, preset: micro, steps: 6, seed: 0,
     data: [short, loho, recovery, aim], val_data: valid, encoder: encoder,
     init_from: [{stage: vla-logic}, {stage: vla-hwm-goal, only: [goal., goal_proj., goal_pos]}],
     set: {lead_in_frames: 30, skip_injected: true, correction_weight: 4.0, command_input: true,
           triangulate_target: true, shift_pixels: [4, 0], primitive_weights: {"pick table": 1.5}}}
  - {name: vla-language, kind: train, component: vla, variant: language, preset: micro, steps: 4, seed: 0,
     data: [short, loho], val_data: valid, init_from: [{stage: vla-logic-base}]}
  - {name: vla-unguided, kind: train, component: vla, variant: unguided, preset: micro, steps: 4, seed: 0,
     data: [short, loho], val_data: valid, init_from: [{stage: vla-logic-base}]}

  # -- the ten components, fp16, with a manifest naming this file and each stage
  - name: checkpoints
    kind: package
    float16: true
    components:
      lwm: lwm
      lwm-language: lwm-language
      encoder: encoder
      state-estimator: state
      vwm: vwm
      vwm-pixel: vwm-pixel
      vla-logic: {stage: vla-logic, set: {n_action_steps: 2}}
      vla-hwm: {stage: vla-hwm, set: {n_action_steps: 2}}
      vla-language: {stage: vla-language, set: {n_action_steps: 2}}
      vla-unguided: {stage: vla-unguided, set: {n_action_steps: 2}}
