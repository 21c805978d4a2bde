# The paper's scale: Qwen3-4B-Instruct + LoRA plans, a PaliGemma / pi0.5-sized VLA acts, SigLIP gives phi, a
# prompted Qwen3-VL estimates the state. The backbones load from local folders (nothing is downloaded): put them
# under /models or edit the paths. A GPU job; `hwm train recipe recipes/paper.yaml --dry-run` sizes every
# stage without loading weights.
name: paper
description: H-WM at the paper's scale (local pretrained backbones, GPU)
stages:
  - {name: traces, kind: traces, problems: 20000, split: train, state_dropout: 0.15}
  - {name: traces-valid, kind: traces, problems: 500, split: valid}
  - {name: lwm, kind: train, component: lwm, preset: paper, steps: 10000, seed: 0, data: [traces],
     val_data: traces-valid, set: {pretrained_path: /models/Qwen3-4B-Instruct-2507}}
  - {name: lwm-language, kind: train, component: lwm, preset: paper, steps: 5000, seed: 0, data: [traces],
     val_data: traces-valid, set: {pretrained_path: /models/Qwen3-4B-Instruct-2507, style: language}}

  # 224 px frames: SigLIP-so400m's input size
  - {name: short, kind: demonstrations, tasks: short, episodes: 2000, split: train, seed_offset: 0, image_size: 224}
  - {name: loho, kind: demonstrations, tasks: loho, episodes: 1000, split: train, seed_offset: 0, image_size: 224}
  - {name: order-loho, kind: demonstrations, tasks: loho, episodes: 1000, split: train, seed_offset: 380000,
     image_size: 224, plan_order: random}
  - {name: aim, kind: demonstrations, tasks: short, episodes: 1000, split: train, seed_offset: 300000,
     image_size: 224, aim_error: 0.7}
  - {name: valid, kind: demonstrations, tasks: short, episodes: 100, split: valid, seed_offset: 0, image_size: 224}
  - {name: loho-valid, kind: demonstrations, tasks: loho, episodes: 50, split: valid, seed_offset: 0,
     image_size: 224}

  # phi: a pretrained SigLIP, used as is (0 steps: the stage writes its config)
  - {name: encoder, kind: train, component: encoder, preset: paper, steps: 0, seed: 0, data: [],
     set: {pretrained_path: /models/siglip-so400m-patch14-224}}
  - {name: short-phi, kind: features, data: short, encoder: encoder}
  - {name: loho-phi, kind: features, data: loho, encoder: encoder}
  - {name: loho-valid-phi, kind: features, data: loho-valid, encoder: encoder}
  # The state estimator is a prompted one-shot VLM: nothing to train (the stage sizes it; the runtime loads
  # it from the path).
  - {name: state, kind: train, component: state, preset: paper, steps: 0, seed: 0, data: [loho-phi],
     set: {pretrained_path: /models/Qwen3-VL-2B-Instruct}}
  - {name: vwm, kind: train, component: vwm, preset: paper, steps: 100000, seed: 0, data: [short-phi, loho-phi],
     val_data: loho-valid-phi, set: {pretrained_path: /models/paligemma-3b-pt-224}}

  - {name: vla-logic, kind: train, component: vla, variant: logic, preset: paper, steps: 60000, seed: 0,
     data: [short, loho, order-loho, aim], val_data: valid, encoder: encoder,
     set: {pretrained_path: /models/paligemma-3b-pt-224, lead_in_frames: 30, skip_injected: true,
           command_input: true}}
  - {name: vla-hwm, kind: train, component: vla, variant: hwm, preset: paper, steps: 30000, seed: 0,
     data: [short, loho, order-loho, aim], val_data: valid, encoder: encoder, init_from: [{stage: vla-logic}],
     set: {pretrained_path: /models/paligemma-3b-pt-224, lead_in_frames: 30, skip_injected: true,
           command_input: true}}
  - {name: vla-language, kind: train, component: vla, variant: language, preset: paper, steps: 30000, seed: 0,
     data: [short, loho], val_data: valid, encoder: encoder, init_from: [{stage: vla-logic}],
     set: {pretrained_path: /models/paligemma-3b-pt-224}}
  - {name: vla-unguided, kind: train, component: vla, variant: unguided, preset: paper, steps: 30000, seed: 0,
     data: [short, loho], val_data: valid, encoder: encoder, init_from: [{stage: vla-logic}],
     set: {pretrained_path: /models/paligemma-3b-pt-224}}

  - name: checkpoints
    kind: package
    float16: false
    limit_mb: 1000000
    components:
      lwm: lwm
      lwm-language: lwm-language
      encoder: encoder
      vwm: vwm
      vla-logic: vla-logic
      vla-hwm: vla-hwm
      vla-language: vla-language
      vla-unguided: vla-unguided
