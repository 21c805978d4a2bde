"""The H-WM loop in LIBERO at micro scale (needs `make setup-libero`; skipped without the extra): a recipe trains
every H-WM component on one short LIBERO episode and LIBERO tasks' traces, and the benchmark's hwm row then plans,
predicts subgoals and drives LIBERO's Panda with them. The models learn nothing useful; the loop is what is tested.
About two minutes on one core."""

import json

import pytest

from hwm.cli import main
from hwm.sim.libero.suite import libero_available

pytestmark = [pytest.mark.libero,
              pytest.mark.skipif(not libero_available(), reason="needs the LIBERO extra (make setup-libero)")]

RECIPE = """
name: libero-test
stages:
  - {name: traces, kind: traces, problems: 0, split: train, short_tasks: false, tasks: [libero-loho/t1]}
  - {name: lwm, kind: train, component: lwm, preset: micro, steps: 300, seed: 0, data: [traces]}
  - {name: demos, kind: demonstrations, backend: libero, tasks: libero-loho/t1, episodes: 1, split: train,
     seed_offset: 0, image_size: 32, imperfect: 0.0, max_steps: 40}
  - {name: encoder, kind: train, component: encoder, preset: micro, steps: 2, seed: 0, data: [demos]}
  - {name: demos-phi, kind: features, data: demos, encoder: encoder}
  - {name: state, kind: train, component: state, preset: micro, steps: 2, seed: 0, data: [demos-phi],
     set: {state_dim: 8, symbols: libero}}
  - {name: vwm, kind: train, component: vwm, preset: micro, steps: 2, seed: 0, data: [demos-phi],
     set: {state_dim: 8, symbols: libero}}
  - {name: vla-hwm, kind: train, component: vla, variant: hwm, preset: micro, steps: 2, seed: 0, data: [demos],
     encoder: encoder, set: {state_dim: 8, action_dim: 7}}
  - name: checkpoints
    kind: package
    components: {lwm: lwm, encoder: encoder, state-estimator: state, vwm: vwm, vla-hwm: vla-hwm}
"""


def test_a_recipe_trains_on_libero_data_and_the_hwm_row_drives_libero_with_it(tmp_path):
    recipe = tmp_path / "libero-test.yaml"
    recipe.write_text(RECIPE)
    out = tmp_path / "out"
    assert main(["train", "recipe", str(recipe), "--out", str(out), "--threads", "1", "--workers", "1"]) == 0
    ck = out / "checkpoints"
    assert set(json.loads((ck / "manifest.json").read_text())["components"]) == {
        "lwm", "encoder", "state-estimator", "vwm", "vla-hwm"}
    vla = json.loads((ck / "vla-hwm" / "config.json").read_text())["model"]
    assert (vla["state_dim"], vla["action_dim"]) == (8, 7)
    assert json.loads((ck / "vwm" / "config.json").read_text())["model"]["symbols"] == "libero"
    rc = main(["benchmark", "--backend", "libero", "--checkpoints", str(ck), "--methods", "hwm", "--suite",
               "libero-loho/t1", "--episodes", "1", "--workers", "1", "--set", "state=true", "--set",
               "subtask_steps=10", "--out", str(tmp_path / "eval")])
    assert rc == 0 and (tmp_path / "eval" / "table.md").is_file()
    episode = json.loads(next((tmp_path / "eval" / "episodes" / "hwm").rglob("*.json")).read_text())
    assert episode["plan_ok"], episode  # the micro planner learnt t1's plan from its traces
    assert episode["control_steps"] > 0 and episode["timing"]["policy"] > 0  # the policy drove LIBERO's Panda
