"""The bad-input and interruption matrix, run as a user runs it: each command below is a real ``hwm`` process.

Every bad input ends in one line ``hwm COMMAND: error: ...`` with exit status 2 and no traceback; nothing
silently runs something else or writes a wrong result. The groups follow docs/cli.md ("Errors and exit codes"):
resumes that would mix options, corrupted checkpoints, Ctrl-C with workers, ranges that would destroy data,
wrong paths, contradictory tasks, arguments that used to end in tracebacks, and other silent results. Finer
cases of each group live next to the code they test (tests/test_cli_bad_input.py, tests/tasks,
tests/models/test_checkpoint_checks.py, tests/evaluation/test_provenance.py, tests/data/test_reports.py,
tests/test_parallel.py).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "checkpoints" / "tiny"
SHORT = "short/alphabet_soup_in_basket"
HWM = [sys.executable, "-c", "from hwm.cli import console; console()"]  # what the hwm executable runs


def hwm(*args: str | Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    return subprocess.run([*HWM, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)


def one_line_error(*args: str | Path, says: str = "") -> str:
    """Run ``hwm ARGS``; assert exit status 2 and one error line (warnings before it allowed) naming ``says``."""
    r = hwm(*args)
    err = r.stderr
    assert r.returncode == 2, (args, r.returncode, err[-3000:], r.stdout[-1000:])
    assert "Traceback" not in err, err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 1 and errors[0].startswith("hwm "), err
    assert says in errors[0], (says, errors[0])
    return errors[0]


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("matrix")


@pytest.fixture(scope="module")
def dataset(work) -> Path:
    """A two-episode annotated dataset of the scripted expert (small images: seconds)."""
    from hwm.data.generate import GenerateJob, annotate, generate

    out = work / "ds"
    generate(GenerateJob(out=str(out), tasks=[SHORT], episodes=2, seed_start=9_100_000, image_size=32,
                         imperfect=0.0), workers=1)
    annotate(out)
    return out


def _copy_checkpoints(dst: Path, manifest: bool = True) -> Path:
    shutil.copytree(TINY, dst)
    if not manifest:
        (dst / "manifest.json").unlink()
    return dst


def _flip_a_weight_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-64] ^= 0x01  # inside the tensor data, far from the header
    path.write_bytes(bytes(data))


# ----------------------------------------------------------------------- 1. resumes that would mix options
def test_1_a_resume_with_other_options_is_refused_naming_the_difference(work):
    out = work / "eval"
    common = ["benchmark", "--methods", "expert", "--suite", SHORT, "--episodes", "1", "--workers", "1",
              "--videos", "0", "--out", out]
    one_line_error(*common, "--set", "subtask_steps=-5", says="subtask_steps")
    assert not out.exists()  # refused before anything ran
    r = hwm(*common, "--set", "subtask_steps=300")
    assert r.returncode == 0, r.stderr[-2000:]
    one_line_error(*common, says="subtask_steps")  # the same command without --set would mix two runs
    r = hwm(*common, "--force-new")
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads((out / "results.json").read_text())["methods"]["expert"]


# ----------------------------------------------------------------------- 2. corrupted checkpoints
@pytest.mark.parametrize("manifest", [True, False], ids=["with-manifest", "without-manifest"])
def test_2_a_flipped_weight_byte_is_refused_by_plan_and_benchmark(work, manifest):
    ckpt = _copy_checkpoints(work / f"flipped-{manifest}", manifest)
    _flip_a_weight_byte(ckpt / "lwm" / "model.safetensors")
    one_line_error("plan", "--task", "loho/t1", "--model", ckpt / "lwm", says="lwm/model.safetensors")
    if manifest:
        return
    one_line_error("benchmark", "--methods", "hwm", "--suite", "loho/t1", "--episodes", "1", "--workers", "1",
                   "--videos", "0", "--checkpoints", ckpt, "--out", work / f"eval-flipped-{manifest}",
                   says="lwm/model.safetensors")


def test_2_a_malformed_manifest_and_a_nan_weight_are_one_line(work):
    from safetensors.torch import load_file, save_file

    from hwm.models.integrity import read_header

    ckpt = _copy_checkpoints(work / "malformed")
    (ckpt / "manifest.json").write_text('{"components": {')
    one_line_error("demo", "--checkpoints", ckpt, says="manifest.json")
    one_line_error("plan", "--task", "loho/t1", "--model", ckpt / "lwm", says="manifest.json")
    nan = _copy_checkpoints(work / "nan", manifest=False)
    weights = nan / "lwm" / "model.safetensors"
    tensors = load_file(str(weights))
    name = sorted(tensors)[0]
    tensors[name] = tensors[name].clone()
    tensors[name].view(-1)[0] = float("nan")
    meta = {k: v for k, v in read_header(weights).items() if k != "hwm_weights_sha256"}
    save_file(tensors, str(weights), metadata=meta)
    one_line_error("plan", "--task", "loho/t1", "--model", nan / "lwm", says=name)


# ----------------------------------------------------------------------- 3. Ctrl-C with two workers
@pytest.mark.parametrize("command", ["benchmark", "generate"])
def test_3_ctrl_c_with_two_workers_stops_within_5_s_and_the_rerun_resumes(work, command):
    out = work / f"interrupted-{command}"
    if command == "benchmark":
        args = ["benchmark", "--methods", "expert", "--suite", SHORT, "--episodes", "6", "--workers", "2",
                "--videos", "0", "--out", out]
        finished = lambda: len(list((out / "episodes").rglob("*.json"))) if (out / "episodes").exists() else 0
    else:
        args = ["data", "generate", "--out", out, "--tasks", SHORT, "--episodes", "8", "--workers", "2",
                "--image-size", "32"]
        finished = lambda: len(list(out.rglob("*.parquet")))
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([*HWM, *map(str, args)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while finished() == 0 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, "finished before it could be interrupted: give it more work"
    t0 = time.time()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert time.time() - t0 < 5, f"stopped {time.time() - t0:.1f} s after Ctrl-C"
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "run the same command again" in err, err[-2000:]
    r = hwm(*args)
    assert r.returncode == 0, r.stderr[-2000:]
    if command == "benchmark":
        results = json.loads((out / "results.json").read_text())
        assert results["methods"]["expert"]["tasks"][SHORT]["episodes"] == 6, results
    else:
        info = json.loads((out / "meta" / "info.json").read_text())
        assert info["total_episodes"] == 8


# ----------------------------------------------------------------------- 4. a bad range never destroys data
def test_4_a_backwards_episode_range_is_refused_and_the_report_stays(dataset):
    report = dataset / "meta" / "annotation_report.json"
    before = report.read_bytes()
    one_line_error("data", "annotate", dataset, "--episodes", "5-2", says="5-2")
    assert report.read_bytes() == before
    r = hwm("data", "inspect", dataset)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]


# ----------------------------------------------------------------------- 5. a wrong path never runs something else
def test_5_a_missing_checkpoints_folder_is_an_error_not_the_expert(work):
    one_line_error("demo", "--checkpoints", "/no/such/dir", "--out", work / "demo", says="/no/such/dir")
    assert not (work / "demo").exists()


# ----------------------------------------------------------------------- 6. contradictory or empty tasks
TASK = """name: {name}
scene: cabinet
instruction: put the butter in the drawer
objects:
  movable: [butter_1, butter_2]
  surface: [table]
  drawer: [drawer_1]
init: {init}
goal: {goal}
"""


@pytest.mark.parametrize(("init", "goal", "says"), [
    ("[(handempty), (open drawer_1), (closed drawer_1), (on butter_1 table), (on butter_2 table)]",
     "[(in butter_1 drawer_1)]", "(closed drawer_1)"),
    ("[(handempty), (grasped butter_1), (open drawer_1), (on butter_2 table)]", "[(in butter_1 drawer_1)]",
     "(grasped butter_1)"),
    ("[(handempty), (open drawer_1), (on butter_1 table), (in butter_1 drawer_1), (on butter_2 table)]",
     "[(in butter_2 drawer_1)]", "butter_1"),
    ("[(handempty), (open drawer_1), (on butter_1 table), (on butter_2 table)]", "[]", "goal"),
], ids=["open-and-closed", "grasped-and-handempty", "two-places", "empty-goal"])
def test_6_a_contradictory_or_empty_task_is_refused(work, init, goal, says):
    path = work / f"task-{abs(hash(init + goal))}.yaml"
    path.write_text(TASK.format(name="bad", init=init, goal=goal))
    line = one_line_error("plan", "--task", path, says=says)
    assert str(path) in line
    one_line_error("check", "--task", path, "--plan", "(pick butter_2 table)", says=says)


# ----------------------------------------------------------------------- 7. arguments that used to be tracebacks
def test_7_bad_arguments_are_one_line(work, dataset):
    a_file = work / "a_file"
    a_file.write_text("x\n")
    not_utf8 = work / "not_utf8.yaml"
    not_utf8.write_bytes(b"name: \xff\xfe\n")
    movable = work / "movable.yaml"
    movable.write_text(TASK.format(name="m", init="[(handempty)]", goal="[(open drawer_1)]")
                       .replace("movable: [butter_1, butter_2]", "movable: 42"))
    cases = [
        (["sim", "--seed", "-1"], "--seed -1"),
        (["demo", "--seed", "-1"], "--seed -1"),
        (["sim", "--expert", "--video", "/proc/no/such/t1.mp4"], "--video"),
        (["plan", "--task", "loho/t1", "--pddl", a_file / "x"], "--pddl"),
        (["data", "inspect", dataset, "--png", a_file / "x.png"], "--png"),
        (["benchmark", "--methods", "expert", "--out", a_file], "--out"),
        (["plan", "--task", "loho/t1", "--drop", "1.5"], "--drop"),
        (["plan", "--task", "loho/t1", "--drop", "nan"], "--drop"),
        (["random", "--min-steps", "8", "--max-steps", "4"], "--min-steps"),
        (["benchmark", "--methods", "expert", "--set", "subtask_steps=abc"], "subtask_steps"),
        (["benchmark", "--methods", "expert", "--set", "subtask_steps=nan"], "subtask_steps"),
        (["plan", "--task", movable], "movable"),
        (["plan", "--task", not_utf8], "UTF-8"),
        (["check", "--task", "loho/t1", "--plan", f"@{work / 'missing-plan.txt'}"], "missing-plan.txt"),
        (["data", "inspect", dataset, "--episode", "99"], "99"),
    ]
    for argv, says in cases:
        one_line_error(*argv, says=says)


def test_7_bad_dataset_metadata_and_truncated_episode_records_are_handled(work, dataset):
    ds = work / "fast"
    shutil.copytree(dataset, ds)
    info = json.loads((ds / "meta" / "info.json").read_text())
    (ds / "meta" / "info.json").write_text(json.dumps({**info, "fps": "fast"}))
    one_line_error("data", "inspect", ds, says="fps")
    # A truncated episode record of an eval folder is redone, not fatal (also for --report-only).
    out = work / "truncated-eval"
    common = ["benchmark", "--methods", "expert", "--suite", SHORT, "--episodes", "1", "--workers", "1",
              "--videos", "0", "--out", out]
    assert hwm(*common).returncode == 0
    record = next((out / "episodes").rglob("*.json"))
    record.write_text(record.read_text()[:20])
    r = hwm(*common, "--report-only")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    r = hwm(*common)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert json.loads(record.read_text())["success"] in (True, False)


# ----------------------------------------------------------------------- 8. other silent results
def test_8_silent_results_are_errors(work, dataset):
    one_line_error("sim", "--steps", "-5", says="--steps -5")
    for setting in ("subtask_steps=-5", "subtask_steps=2.5", "replan=maybe"):
        one_line_error("benchmark", "--methods", "expert", "--suite", SHORT, "--episodes", "1", "--set", setting,
                       "--out", work / "never", says=setting.split("=")[0])
    assert not (work / "never").exists()
    ds = work / "truncated"
    shutil.copytree(dataset, ds)
    data = next((ds / "data").rglob("*.parquet"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    one_line_error("data", "inspect", ds, says=data.name)
    frames = work / "frames"
    shutil.copytree(dataset, frames)
    info = json.loads((frames / "meta" / "info.json").read_text())
    (frames / "meta" / "info.json").write_text(json.dumps({**info, "total_frames": info["total_frames"] + 7}))
    r = hwm("data", "inspect", frames)
    assert "total_frames" in r.stdout + r.stderr, (r.stdout[-2000:], r.stderr[-2000:])
