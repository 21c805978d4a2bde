# The H-WM components at micro scale, trained on data recorded in LIBERO's own scenes (needs the LIBERO extra,
# `make setup-libero`, and runs in its venv): a test that the whole loop (LIBERO demonstrations -> encoder, state
# estimator, visual world model, H-WM policy; LIBERO problems' traces -> logical world model -> the benchmark in
# LIBERO) runs end to end, not a usable model. The logical world model's traces are the reference plans of the
# LIBERO tasks themselves (no random problems exist over LIBERO's objects yet), so it is trained on the goals it is
# evaluated on.
name: libero-micro
description: micro H-WM components trained on a few LIBERO episodes (a test of the LIBERO loop, not a usable model)
stages:
  - {name: traces, kind: traces, problems: 0, split: train, short_tasks: false, tasks: [libero-loho]}
  # long enough for the micro model to learn the five plans by heart (a few seconds)
  - {name: lwm, kind: train, component: lwm, preset: micro, steps: 600, seed: 0, data: [traces]}

  # two episodes of libero-loho/t1 on TRAIN layouts, 64 px cameras (LIBERO's datasets: 256 px)
  - {name: demos, kind: demonstrations, backend: libero, tasks: libero-loho/t1, episodes: 2, split: train,
     seed_offset: 0, image_size: 64, imperfect: 0.0}
  - {name: encoder, kind: train, component: encoder, preset: micro, steps: 4, seed: 0, data: [demos]}
  - {name: demos-phi, kind: features, data: demos, encoder: encoder}
  # LIBERO's 8-D state (end effector, axis-angle, fingers), 7-D OSC_POSE action and object names
  - {name: state, kind: train, component: state, preset: micro, steps: 10, seed: 0, data: [demos-phi],
     set: {state_dim: 8, symbols: libero}}
  - {name: vwm, kind: train, component: vwm, preset: micro, steps: 10, seed: 0, data: [demos-phi],
     set: {state_dim: 8, symbols: libero}}
  - {name: vla-hwm, kind: train, component: vla, variant: hwm, preset: micro, steps: 6, seed: 0, data: [demos],
     encoder: encoder, set: {state_dim: 8, action_dim: 7}}

  - name: checkpoints
    kind: package
    float16: true
    components:
      lwm: lwm
      encoder: encoder
      state-estimator: state
      vwm: vwm
      vla-hwm: vla-hwm
