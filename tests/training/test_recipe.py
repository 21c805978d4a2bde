"""Recipes (hwm/training/recipe.py): validation before anything runs, keyed stage folders, skip on rerun,
resume after an interrupt, --only / --from, dry-run parameter counts, and recipes/micro.yaml end to end."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hwm.training.recipe import DONE_FILE, STAGE_FILE, RecipeError, RunOptions, install, load_recipe, plan, run_recipe

ROOT = Path(__file__).resolve().parents[2]
RECIPES = ROOT / "recipes"

TRACES = """
  - {name: traces, kind: traces, problems: 12, split: train, max_steps: 4, short_tasks: false}
"""
LWM = """
  - {name: lwm, kind: train, component: lwm, preset: micro, steps: 8, seed: 0, data: [traces],
     checkpoint_every: 4}
"""


def _write(tmp_path: Path, body: str, name: str = "r.yaml") -> Path:
    path = tmp_path / name
    path.write_text("name: test\nstages:\n" + textwrap.dedent(body).strip("\n") + "\n")
    return path


BAD = [
    ("  - {name: a, kind: cook}", "stage 'a', field 'kind': unknown stage kind 'cook'"),
    ("  - {name: a, kind: traces, split: train}", "stage 'a', field 'problems': missing"),
    ("  - {name: a, kind: traces, problems: 3, split: train, dropout: 0.1}",
     "stage 'a', field 'dropout': unknown field for a traces stage"),
    ("  - {name: a, kind: traces, problems: many, split: train}", "stage 'a', field 'problems': takes int, got 'many'"),
    ("  - {name: a, kind: traces, problems: '5', split: train}", "stage 'a', field 'problems': takes int, got '5'"),
    ("  - {name: a, kind: features, data: nope, encoder: nope}",
     "stage 'a', field 'data': names stage 'nope', which the recipe does not define"),
    (TRACES + "  - {name: l, kind: train, component: lwm, steps: 2, seed: 0, data: [traces], set: {lr: fast}}",
     "stage 'l', field 'set':"),
    (TRACES + "  - {name: l, kind: train, component: lwm, steps: 2, seed: 0, data: [traces], set: {steps: 3}}",
     "stage 'l', field 'set': 'steps' is a field of the stage itself"),
    (TRACES + "  - {name: l, kind: train, component: lwm, steps: 2, seed: 0, data: [traces], set: {nlayers: 3}}",
     "stage 'l', field 'set': the lwm config has no field 'nlayers'"),
    (TRACES + "  - {name: v, kind: train, component: vla, steps: 2, seed: 0, data: [traces], variant: logic}",
     "stage 'v', field 'data[0]': names 'traces', a traces stage; expected demonstrations or recovery or features"),
    ("""
  - {name: d, kind: demonstrations, tasks: short, episodes: 1, split: train, seed_offset: 0}
  - {name: a, kind: train, component: vla, variant: logic, steps: 1, seed: 0, data: [d], init_from: [{stage: b}]}
  - {name: b, kind: train, component: vla, variant: logic, steps: 1, seed: 0, data: [d], init_from: [{stage: a}]}
""", "the stages form a cycle: a -> b -> a"),
    ("""
  - {name: d, kind: demonstrations, tasks: short, episodes: 1, split: train, seed_offset: 0}
  - {name: a, kind: train, component: vla, variant: logic, steps: 1, seed: 0, data: [d],
     init_from: [{stage: d, only: [goal.]}]}
""", "stage 'a', field 'init_from[0]': names 'd', a demonstrations stage; expected train"),
    ("""
  - {name: d, kind: demonstrations, tasks: short, episodes: 1, split: train, seed_offset: 0}
  - {name: v, kind: train, component: vla, variant: logic, steps: 1, seed: 0, data: [d]}
  - {name: e, kind: train, component: encoder, steps: 1, seed: 0, data: [d], init_from: [{stage: v}]}
""", "stage 'e', field 'init_from': only vla and vwm stages take 'init_from'"),
    ("""
  - {name: d, kind: demonstrations, tasks: short, episodes: 1, split: train, seed_offset: 0}
  - {name: e, kind: train, component: encoder, steps: 1, seed: 0, data: [d]}
  - {name: f, kind: features, data: d, encoder: e}
  - {name: w, kind: train, component: vwm, steps: 1, seed: 0, data: [f]}
  - {name: x, kind: train, component: vwm, steps: 1, seed: 0, data: [f], init_from: [{stage: w, only: [flow.]}]}
""", "stage 'x', field 'init_from': a vwm stage starts from one earlier vwm stage, whole"),
    ("""
  - {name: d, kind: demonstrations, tasks: short, episodes: 1, split: train, seed_offset: 0}
  - {name: e, kind: train, component: encoder, steps: 1, seed: 0, data: [d]}
  - {name: f, kind: features, data: d, encoder: e}
  - {name: v, kind: train, component: vla, variant: logic, steps: 1, seed: 0, data: [d]}
  - {name: x, kind: train, component: vwm, steps: 1, seed: 0, data: [f], init_from: [{stage: v}]}
""", "stage 'x', field 'init_from[0]': names 'v', which trains vla; expected vwm"),
    ("  - {name: d, kind: demonstrations, tasks: short, episodes: 1, split: train, seed_offset: 0, backend: isaac}",
     "stage 'd', field 'backend': one of builtin, libero, got 'isaac'"),
    ("  - {name: d, kind: demonstrations, tasks: libero-loho/t9, episodes: 1, split: train, seed_offset: 0,"
     " backend: libero}", "stage 'd':"),
    ("  - {name: a, kind: traces, problems: 0, split: train, tasks: [libero-loho/t9]}", "stage 'a':"),
    ("  - {name: d, kind: demonstrations, tasks: short, episodes: 1, split: test, seed_offset: 0}",
     "stage 'd', field 'split': one of train, valid, eval"),
    ("  - {name: d, kind: demonstrations, tasks: short/no_such_task, episodes: 1, split: train, seed_offset: 0}",
     "stage 'd':"),
]


@pytest.mark.parametrize(("body", "message"), BAD)
def test_a_bad_recipe_is_refused_in_one_line_naming_the_file_stage_and_field(tmp_path, body, message):
    path = _write(tmp_path, body)
    with pytest.raises(RecipeError) as err:
        load_recipe(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text, text


def test_only_refuses_a_stage_whose_inputs_are_missing_before_anything_runs(tmp_path):
    recipe = load_recipe(_write(tmp_path, TRACES + LWM))
    with pytest.raises(RecipeError, match=r"stage 'lwm', field 'data': input stage 'traces' is neither done"):
        plan(recipe, tmp_path / "out", only=["lwm"])
    assert not (tmp_path / "out").exists()
    with pytest.raises(RecipeError, match="does not define"):
        plan(recipe, tmp_path / "out", only=["lvm"])


def test_a_finished_stage_is_skipped_and_a_changed_one_gets_a_new_folder(tmp_path):
    path = _write(tmp_path, TRACES + LWM)
    out = tmp_path / "out"
    lines: list[str] = []
    first = {p.stage.name: p for p in run_recipe(load_recipe(path), out, options=RunOptions(echo=lines.append))}
    assert (first["lwm"].folder / DONE_FILE).is_file() and (first["lwm"].product / "config.json").is_file()
    record = json.loads((first["lwm"].folder / STAGE_FILE).read_text())
    assert record["inputs"]["data[0]"] == {"stage": "traces", "key": first["traces"].key}
    assert record["config"]["training"]["steps"] == 8 and (out / "lwm").resolve() == first["lwm"].folder.resolve()
    ran: list[str] = []
    again = run_recipe(load_recipe(path), out, options=RunOptions(echo=lines.append, before_stage=lambda p: ran.append(
        p.stage.name)))
    assert ran == [] and all(p.source == "done" for p in again)
    # One more trace problem: the traces stage and the lwm stage that reads it both get new keys.
    path.write_text(path.read_text().replace("problems: 12", "problems: 13"))
    changed = {p.stage.name: p for p in plan(load_recipe(path), out)}
    assert all(changed[n].key != first[n].key and changed[n].source == "run" for n in ("traces", "lwm"))


def test_an_interrupted_training_stage_resumes_to_the_same_weights_as_an_uninterrupted_run(tmp_path, monkeypatch,
                                                                                          caplog):
    import logging

    from safetensors.torch import load_file

    from hwm.training.loop import Trainer

    path = _write(tmp_path, TRACES + LWM)
    whole = {p.stage.name: p for p in run_recipe(load_recipe(path), tmp_path / "whole", options=RunOptions(echo=str))}

    save = Trainer.save_checkpoint

    def interrupted(self):  # Ctrl-C right after the step-4 checkpoint, in the middle of the 8 steps
        folder = save(self)
        if self.step == 4:
            raise KeyboardInterrupt
        return folder

    monkeypatch.setattr(Trainer, "save_checkpoint", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_recipe(load_recipe(path), tmp_path / "cut", options=RunOptions(echo=str))
    monkeypatch.setattr(Trainer, "save_checkpoint", save)
    cut = {p.stage.name: p for p in plan(load_recipe(path), tmp_path / "cut")}
    assert cut["traces"].source == "done" and cut["lwm"].source == "run"  # no done marker: it runs again
    with caplog.at_level(logging.INFO, logger="hwm.training.lwm"):
        resumed = {p.stage.name: p for p in run_recipe(load_recipe(path), tmp_path / "cut",
                                                       options=RunOptions(echo=str))}
    assert "resumed from step 4" in caplog.text  # it went on from the checkpoint, it did not start over
    a = load_file(str(whole["lwm"].product / "model.safetensors"))
    b = load_file(str(resumed["lwm"].product / "model.safetensors"))
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)
    state = json.loads(max((resumed["lwm"].folder / "run/checkpoints").glob("step-*/trainer_state.json")).read_text())
    assert state["step"] == 8



def test_ctrl_c_in_a_training_stage_stops_with_a_checkpoint_and_the_same_command_resumes_to_the_same_weights(
        tmp_path, caplog):
    """A real SIGINT to `hwm train recipe` (its whole process group, as a terminal sends it) mid training."""
    import logging
    import os
    import signal
    import time

    import torch
    from safetensors.torch import load_file

    path = _write(tmp_path, TRACES + LWM.replace("steps: 8", "steps: 60").replace("checkpoint_every: 4",
                                                                                  "checkpoint_every: 1000"))
    cut = tmp_path / "cut"
    code = "import sys; from hwm.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, "train", "recipe", str(path), "--out", str(cut),
                             "--workers", "1", "--threads", "1"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not any(
            m.stat().st_size for m in cut.glob("lwm-*/run/metrics.jsonl")):  # training is under way
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted at step" in err and "run the same command again to resume" in err, err[-2000:]
    (ckpt,) = cut.glob("lwm-*/run/checkpoints/step-*")  # checkpoint_every 1000: the one Ctrl-C saved
    step = int(ckpt.name.split("-")[1])
    assert 10 <= step < 60
    threads = torch.get_num_threads()
    try:  # the rerun of the same command, and an uninterrupted run, here with the same single thread
        with caplog.at_level(logging.INFO, logger="hwm.training.lwm"):
            resumed = {p.stage.name: p for p in run_recipe(load_recipe(path), cut,
                                                           options=RunOptions(threads=1, workers=1, echo=str))}
        whole = {p.stage.name: p for p in run_recipe(load_recipe(path), tmp_path / "whole",
                                                     options=RunOptions(threads=1, workers=1, echo=str))}
    finally:
        torch.set_num_threads(threads)
    assert f"resumed from step {step}" in caplog.text
    a = load_file(str(whole["lwm"].product / "model.safetensors"))
    b = load_file(str(resumed["lwm"].product / "model.safetensors"))
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)

def test_only_with_from_says_when_an_input_is_done_from_the_recipes_own_component(tmp_path):
    # short-phi is done in the run folder from the recipe's own encoder; --from would read the packaged encoder
    # instead, so that short-phi is not what vwm would read: the error names the folder and the way out.
    recipe = load_recipe(RECIPES / "micro.yaml")
    done = tmp_path / "out" / "short-phi-0123456789"
    done.mkdir(parents=True)
    (done / "done.json").write_text("{}")
    with pytest.raises(RecipeError, match=r"short-phi-0123456789 is done from the recipe's own encoder, which "
                                          r"--from replaces with the packaged one: add encoder to --only"):
        plan(recipe, tmp_path / "out", only=["vwm"], from_dir=ROOT / "checkpoints/tiny")


def test_only_with_from_takes_packaged_components_instead_of_their_stages(tmp_path):
    recipe = load_recipe(RECIPES / "micro.yaml")
    tiny = ROOT / "checkpoints/tiny"
    with pytest.raises(RecipeError, match="input stage 'short' is neither done"):
        plan(recipe, tmp_path / "out", only=["vla-hwm"], from_dir=tiny)  # data stages are never packaged
    with pytest.raises(RecipeError, match="--from takes"):
        plan(recipe, tmp_path / "out", from_dir=tiny)
    plans = run_recipe(recipe, tmp_path / "out", only=["checkpoints"], from_dir=tiny, options=RunOptions(echo=str))
    taken = {p.stage.name: p for p in plans if p.source == "from"}
    assert taken["vla-hwm"].product == tiny / "vla-hwm" and taken["state"].product == tiny / "state-estimator"
    assert len(taken) == 10 and not any(p.source == "done" for p in plans if p.stage.kind != "package")
    # What is taken is kept byte for byte, with the manifest entries that say what made it.
    manifest = json.loads((tmp_path / "out/checkpoints/manifest.json").read_text())
    assert manifest["components"] == json.loads((tiny / "manifest.json").read_text())["components"]
    assert (tmp_path / "out/checkpoints/vla-logic/model.safetensors").read_bytes() == \
        (tiny / "vla-logic/model.safetensors").read_bytes()


def test_a_stage_rebuilt_with_from_replaces_only_its_component(tmp_path):
    recipe = load_recipe(RECIPES / "micro.yaml")
    tiny = ROOT / "checkpoints/tiny"
    plans = run_recipe(recipe, tmp_path / "out", only=["traces", "traces-valid", "lwm", "checkpoints"],
                       from_dir=tiny, options=RunOptions(threads=1, echo=str))
    pkg = next(p for p in plans if p.stage.kind == "package").folder
    manifest = json.loads((pkg / "manifest.json").read_text())["components"]
    shipped = json.loads((tiny / "manifest.json").read_text())["components"]
    assert manifest["lwm"]["stage"] == "lwm" and manifest["lwm"]["recipe"].endswith("micro.yaml")
    assert manifest["lwm"]["files"] != shipped["lwm"]["files"]
    assert {k: v for k, v in manifest.items() if k != "lwm"} == {k: v for k, v in shipped.items() if k != "lwm"}


def test_a_partial_package_leaves_out_what_is_not_built_yet(tmp_path):
    path = _write(tmp_path, TRACES + LWM + """
  - {name: lwm-language, kind: train, component: lwm, preset: micro, steps: 4, seed: 0, data: [traces]}
  - {name: pkg, kind: package, components: {lwm: lwm, lwm-language: lwm-language}}
""")
    recipe = load_recipe(path)
    with pytest.raises(RecipeError, match="stage 'pkg', field 'components': input stage 'lwm-language' is neither"):
        plan(recipe, tmp_path / "out", only=["traces", "lwm", "pkg"])
    with pytest.raises(RecipeError, match="--partial: none of its components"):
        plan(recipe, tmp_path / "out", only=["pkg"], partial=True)
    plans = run_recipe(recipe, tmp_path / "out", only=["traces", "lwm", "pkg"], partial=True,
                       options=RunOptions(threads=1, echo=str))
    pkg = next(p for p in plans if p.stage.name == "pkg")
    assert pkg.left_out == ["lwm-language"]
    manifest = json.loads((pkg.folder / "manifest.json").read_text())
    assert list(manifest["components"]) == ["lwm"] and not (pkg.folder / "lwm-language").exists()
    with pytest.raises(RecipeError, match="names no `path`"):
        install(pkg)
    pkg.config["path"] = str(tmp_path / "installed")
    (tmp_path / "installed").mkdir()
    (tmp_path / "installed/stale.txt").write_text("replaced")
    assert sorted(x.name for x in install(pkg).iterdir()) == ["lwm", "manifest.json"]  # not the runner's records


def test_a_package_from_a_packaged_folder_keeps_only_its_components_with_its_settings_and_paths(tmp_path):
    # A rebuild folder keeps the trained settings and its own paths; the stage that makes the folder to run
    # applies its `set` and names its own `path`, and leaves out the components it does not list.
    tiny = ROOT / "checkpoints/tiny"
    path = _write(tmp_path, """
  - {name: d, kind: demonstrations, tasks: short, episodes: 1, split: train, seed_offset: 0}
  - {name: e, kind: train, component: encoder, preset: micro, steps: 1, seed: 0, data: [d]}
  - {name: vla-hwm, kind: train, component: vla, variant: hwm, preset: micro, steps: 1, seed: 0, data: [d],
     encoder: e}
  - {name: pkg, kind: package, path: somewhere/else,
     components: {encoder: e, vla-hwm: {stage: vla-hwm, set: {n_action_steps: 3}}}}
""")
    plans = run_recipe(load_recipe(path), tmp_path / "out", only=["pkg"], from_dir=tiny,
                       options=RunOptions(echo=str))
    out = next(p for p in plans if p.stage.name == "pkg").folder
    assert sorted(x.name for x in out.iterdir() if x.is_dir()) == ["encoder", "vla-hwm"]
    shipped = json.loads((tiny / "manifest.json").read_text())["components"]
    manifest = json.loads((out / "manifest.json").read_text())["components"]
    assert manifest["encoder"] == shipped["encoder"]  # nothing to change: byte for byte
    cfg = json.loads((out / "vla-hwm/config.json").read_text())
    assert cfg["inference"]["n_action_steps"] == 3 and cfg["derived"]["encoder_path"] == "somewhere/else/encoder"
    assert manifest["vla-hwm"]["set"] == {"n_action_steps": 3}
    assert manifest["vla-hwm"]["note"] == shipped["vla-hwm"]["note"]  # what made it is still recorded
    assert manifest["vla-hwm"]["files"]["model.safetensors"] == shipped["vla-hwm"]["files"]["model.safetensors"]


def _hwm(*args: str) -> subprocess.CompletedProcess:
    code = "import sys; from hwm.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT, timeout=600)


@pytest.mark.parametrize("name", ["tiny", "paper", "libero-micro"])
def test_the_shipped_recipes_resolve_and_print_parameter_counts_without_loading_weights(name, tmp_path):
    r = _hwm("train", "recipe", f"recipes/{name}.yaml", "--dry-run", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "dry run: every stage resolved and validated" in r.stdout
    counts = [line for line in r.stdout.splitlines() if "M parameters" in line]
    recipe = load_recipe(RECIPES / f"{name}.yaml")
    assert len(counts) == sum(st.kind == "train" for st in recipe.stages.values())
    assert not (tmp_path / "out").exists()
    if name == "paper":  # Qwen3-4B from its published shapes, the PaliGemma-sized VLA from the preset's
        lwm = next(line for line in counts if "qwen3-4b" in line)
        assert 3_900 < float(lwm.split("M parameters")[0].replace(",", "")) < 4_100


def test_the_micro_recipe_runs_end_to_end_and_the_benchmark_runs_on_its_package(tmp_path):
    import time

    t0 = time.time()
    out = tmp_path / "micro"
    plans = run_recipe(load_recipe(RECIPES / "micro.yaml"), out, options=RunOptions(threads=1, workers=2, echo=str))
    seconds = time.time() - t0
    pkg = next(p for p in plans if p.stage.kind == "package").folder
    manifest = json.loads((pkg / "manifest.json").read_text())
    assert len(manifest["components"]) == 10
    for name, entry in manifest["components"].items():
        assert entry["recipe"].endswith("micro.yaml") and entry["stage"] and "command" not in entry, name
        assert str(out) not in json.dumps({k: v for k, v in entry.items() if k != "config"}), name
    vla = manifest["components"]["vla-hwm"]
    assert vla["config"]["inference"]["n_action_steps"] == 2
    assert vla["stage_config"]["config"]["init_from"][1]["only"] == ["goal.", "goal_proj.", "goal_pos"]
    r = _hwm("benchmark", "--checkpoints", str(out / "checkpoints"), "--methods", "hwm", "--suite", "loho/t1",
             "--episodes", "1", "--workers", "1", "--videos", "0", "--set", "subtask_steps=5",
             "--out", str(tmp_path / "bench"))
    assert r.returncode == 0, r.stderr[-2000:]
    assert list(json.loads((tmp_path / "bench/results.json").read_text())["methods"]) == ["hwm"]
    assert seconds < 180, f"the micro recipe took {seconds:.0f} s"


def test_the_recovery_stage_completes_steps_as_the_runtime_does():
    from hwm.runtime.controller import COMPLETION_STEPS
    from hwm.training import recipe

    assert recipe.COMPLETION_STEPS == COMPLETION_STEPS
