"""Every bad input to the command line is one line ``hwm COMMAND: error: ...`` and exit status 2; a bug is one line
and exit status 1 (its traceback only with --verbose); nothing falls back silently to something else.

The property test at the end feeds hostile values to every option of every subcommand with the commands stubbed
out: it checks the parse-time types and the startup checks, and that no value reaches a traceback."""

from __future__ import annotations

import argparse
import json
import random
from pathlib import Path

import numpy as np
import pytest

import hwm.cli
from hwm.cli import args as types
from hwm.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def _run(argv: list[str], capsys) -> tuple[int, str]:
    """(exit status, stderr) of ``hwm ARGV``, whether the command returns or exits."""
    capsys.readouterr()
    try:
        rc = main(argv)
    except SystemExit as exit_:
        rc = exit_.code if isinstance(exit_.code, int) else 1
    return rc, capsys.readouterr().err


def _one_line_error(argv: list[str], capsys, *needles: str) -> str:
    rc, err = _run(argv, capsys)
    lines = err.strip().splitlines()
    assert rc == 2, (argv, rc, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("hwm") and ": error: " in lines[0], lines[0]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture
def a_file(tmp_path) -> Path:
    path = tmp_path / "a_file"
    path.write_text("not a folder\n")
    return path


# ------------------------------------------------------------------------------------------ the commands


def test_negative_seeds_are_refused(capsys):
    _one_line_error(["sim", "--seed", "-1"], capsys, "hwm sim: error: --seed -1: must be >= 0")
    _one_line_error(["demo", "--seed", "-1"], capsys, "hwm demo: error: --seed -1: must be >= 0")


def test_negative_steps_are_refused_not_run_as_zero(capsys):
    _one_line_error(["sim", "--steps", "-5"], capsys, "--steps -5: must be >= 1")


@pytest.mark.parametrize("value", ["1.5", "nan", "-0.1", "inf"])
def test_drop_outside_0_1_is_refused(value, capsys):
    _one_line_error(["plan", "--task", "loho/t1", "--drop", value], capsys, f"--drop {value}: must be")


def test_random_with_min_above_max_is_refused(capsys):
    _one_line_error(["random", "--min-steps", "5", "--max-steps", "2"], capsys,
                    "--min-steps 5 is larger than --max-steps 2")
    _one_line_error(["random", "--max-steps", "40"], capsys, "--max-steps 40: must be <= 20")


def test_unwritable_outputs_are_refused_before_anything_runs(tmp_path, a_file, capsys, monkeypatch):
    from hwm.cli import sim

    monkeypatch.setattr(sim, "run", lambda args: pytest.fail("ran with an unwritable --video"))
    _one_line_error(["sim", "--video", str(a_file / "v.mp4")], capsys, f"--video {a_file}/v.mp4",
                    "is a file, not a folder")
    _one_line_error(["sim", "--video", str(tmp_path)], capsys, "is a folder; give a file name")
    _one_line_error(["plan", "--task", "loho/t1", "--pddl", "/proc/x/y"], capsys, "--pddl /proc/x/y",
                    "cannot write in /proc")
    _one_line_error(["plan", "--task", "loho/t1", "--pddl", str(a_file / "p.pddl")], capsys, "--pddl")
    _one_line_error(["demo", "--out", str(a_file)], capsys, f"--out {a_file}: is a file, not a folder")
    _one_line_error(["demo", "--out", str(a_file / "sub")], capsys, "is a file, not a folder")
    _one_line_error(["benchmark", "--methods", "expert", "--out", "/proc/x/y"], capsys, "--out /proc/x/y")
    _one_line_error(["train", "lwm", "--traces", str(tmp_path), "--out", str(a_file)], capsys, "--out")


@pytest.mark.parametrize(("setting", "says"), [
    ("subtask_steps=abc", "takes int, got 'abc'"),
    ("subtask_steps=nan", "takes int, got 'nan'"),
    ("subtask_steps=NaN", "not a finite number"),
    ("subtask_steps=-5", "subtask_steps must be >= 1"),
    ("subtask_steps=2.5", "takes int, got 2.5"),
    ("replan=maybe", "takes bool, got 'maybe'"),
    ("completion_threshold=1e999", "not a finite number"),
    ("max_replans=-1", "max_replans must be >= 0"),
    ("state=maybe", "state takes one of estimated, true"),
    ("subtask_step=5", "did you mean subtask_steps"),
    ("subtask_steps", "expected KEY=VALUE"),
])
def test_benchmark_settings_are_typed_when_parsed(setting, says, tmp_path, capsys):
    out = tmp_path / "bench"
    _one_line_error(["benchmark", "--methods", "expert", "--suite", "short/open_drawer", "--episodes", "1",
                     "--out", str(out), "--set", setting], capsys, f"--set {setting}", says)
    assert not out.exists()  # refused before a worker started


def test_benchmark_settings_come_typed(monkeypatch):
    opts = types.method_options(["subtask_steps=400", "replan=true", "state=true", "n_action_steps=2"])
    assert opts == {"subtask_steps": 400, "replan": True, "state": "true", "n_action_steps": 2}
    assert type(types.method_options(["completion_threshold=1"])["completion_threshold"]) is float


@pytest.mark.parametrize(("setting", "says"), [
    ("num_denoise_steps=abc", "takes int"), ("num_denoise_steps=nan", "takes int"),
    ("num_denoise_steps=-5", "must be >= 1"), ("num_denoise_steps=2.5", "takes int"),
    ("subtask_steps=5", "unknown setting 'subtask_steps'"),
])
def test_eval_vla_settings_are_typed_when_parsed(setting, says, tmp_path, capsys):
    _one_line_error(["eval", "vla", "--model", str(tmp_path), "--set", setting], capsys, f"--set {setting}", says)


@pytest.mark.parametrize(("setting", "says"), [
    ("lr=NaN", "not a finite number"), ("lr=nan", "takes float"), ("steps=2.5", "takes int"),
    ("steps=abc", "takes int"), ("nosuch=1", "no field 'nosuch'"),
])
def test_training_settings_are_typed_when_parsed(setting, says, tmp_path, capsys):
    _one_line_error(["train", "lwm", "--traces", str(tmp_path), "--set", setting], capsys, f"--set {setting}", says)


def test_search_settings_are_typed_when_parsed(tmp_path, capsys):
    _one_line_error(["eval", "lwm", "--model", str(tmp_path), "--search", "best_of=abc"], capsys,
                    "--search best_of=abc", "takes int")
    _one_line_error(["eval", "lwm", "--model", str(tmp_path), "--dropouts", "0.1,2"], capsys, "--dropouts 0.1,2")


def test_a_missing_plan_file_is_one_line(tmp_path, capsys):
    _one_line_error(["check", "--task", "loho/t1", "--plan", f"@{tmp_path}/missing"], capsys,
                    f"--plan @{tmp_path}/missing: no such file")
    _one_line_error(["check", "--task", "loho/t1", "--plan", f"@{tmp_path}"], capsys, "is a folder")
    bad = tmp_path / "plan.txt"
    bad.write_bytes(b"\xff\xfe(pick butter_1 table)")
    _one_line_error(["check", "--task", "loho/t1", "--plan", f"@{bad}"], capsys, "not UTF-8 text")
    good = tmp_path / "good.txt"
    good.write_text("(pick butter_1 table) (put-in butter_1 drawer_1)")
    assert _run(["check", "--task", "loho/t1", "--plan", f"@{good}"], capsys)[0] == 1  # read: a failing plan


def test_demo_refuses_a_missing_or_unverifiable_checkpoints_folder(tmp_path, capsys, monkeypatch):
    from hwm.cli import demo

    monkeypatch.setattr(demo, "run", lambda args: pytest.fail("the demo ran something else"))
    _one_line_error(["demo", "--checkpoints", "/no/such/dir"], capsys, "--checkpoints /no/such/dir: no such folder",
                    "checkpoints/tiny", "--method expert")
    _one_line_error(["demo", "--checkpoints", str(tmp_path)], capsys, "no manifest.json")
    monkeypatch.setattr(demo, "run", lambda args: 0)
    assert _run(["demo", "--method", "expert", "--checkpoints", "/no/such/dir"], capsys)[0] == 0  # needs none


def test_benchmark_refuses_a_missing_checkpoints_folder(capsys):
    _one_line_error(["benchmark", "--methods", "hwm", "--checkpoints", "/no/such/dir"], capsys,
                    "--checkpoints /no/such/dir: no such folder")
    _one_line_error(["benchmark", "--methods", "expert", "--first-seed", "5"], capsys, "--first-seed 5")


def test_missing_inputs_are_one_line(tmp_path, a_file, capsys):
    _one_line_error(["data", "inspect", str(tmp_path / "none")], capsys, "hwm data inspect: error: ROOT",
                    "no such folder")
    _one_line_error(["data", "inspect", str(a_file)], capsys, "is a file, expected a folder")
    _one_line_error(["eval", "state", "--model", "/no/such", "--data", str(tmp_path)], capsys, "--model /no/such")
    _one_line_error(["train", "recipe", str(tmp_path)], capsys, "is a folder, expected a file")


def test_a_non_utf8_input_file_names_the_file(tmp_path, capsys):
    bad = tmp_path / "recipe.yaml"
    bad.write_bytes(b"name: x\nstages: \xff\xfe\n")
    _one_line_error(["train", "recipe", str(bad), "--dry-run", "--out", str(tmp_path / "o")], capsys,
                    f"{bad}: not UTF-8 text")
    task = tmp_path / "task.yaml"
    task.write_bytes(b"\xff\xfe")
    _one_line_error(["plan", "--task", str(task)], capsys, "not UTF-8")


def _micro_dataset(root: Path) -> Path:
    """Three short synthetic episodes in the LeRobot v3 layout (no simulator; about a second)."""
    from hwm.data.lerobot_format import CAMERAS, Episode, finalize, stage_episode

    staging = root.parent / "staging"
    for i in range(3):
        rng = np.random.default_rng(i)
        ep = Episode("short/pick_bowl", "pick up the black bowl", meta={"seed": i, "success": True})
        for t in range(8):
            ep.add({"observation.state": rng.normal(size=5).astype(np.float32),
                    "action": rng.uniform(-1, 1, size=5).astype(np.float32),
                    "logic.state": "(handempty)", "logic.action": "(a0)", "logic.subtask_index": 0,
                    "logic.keyframe": t == 7, "logic.subtask_done": t == 7},
                   {cam: np.full((32, 32, 3), 20 * t, np.uint8) for cam in CAMERAS})
        stage_episode(staging, i, ep, fps=20)
    finalize(root, staging, fps=20)
    return root


def test_dataset_commands_refuse_bad_episodes(tmp_path, capsys):
    ds = _micro_dataset(tmp_path / "ds")
    before = sorted(p.relative_to(ds) for p in ds.rglob("*"))
    _one_line_error(["data", "inspect", str(ds), "--episode", "99"], capsys, "has no episode 99")
    _one_line_error(["data", "inspect", str(ds), "--episode", "-1"], capsys, "--episode -1: must be >= 0")
    _one_line_error(["data", "annotate", str(ds), "--episodes", "5-2"], capsys, "--episodes 5-2: range 5-2 runs "
                    "backwards")
    _one_line_error(["data", "annotate", str(ds), "--episodes", "1,99"], capsys, "has no episode 99")
    _one_line_error(["data", "inspect", str(ds), "--png", str(ds / "meta/info.json" / "x.png")], capsys, "--png")
    assert sorted(p.relative_to(ds) for p in ds.rglob("*")) == before  # nothing written


def test_episode_lists():
    assert types.parse_episode_list("0-2,7") == [0, 1, 2, 7]
    assert types.parse_episode_list(None) is None
    for bad in ("5-2", "a", "", "1,,2", "-1", "1-", "3-x"):
        with pytest.raises(types.BadValue):
            types.episode_list(bad)


# ------------------------------------------------------------------------------------------ the error path


def _failing(monkeypatch, exc: BaseException) -> None:
    from hwm.cli import logic

    def boom(args):
        raise exc

    monkeypatch.setattr(logic, "cmd_tasks", boom)


@pytest.mark.parametrize(("exc", "says"), [
    (PermissionError(13, "Permission denied", "/data/out.json"), "/data/out.json: permission denied"),
    (IsADirectoryError(21, "Is a directory", "/data"), "/data: is a folder, expected a file"),
    (NotADirectoryError(20, "Not a directory", "/data/f/x"), "/data/f/x: a part of the path is a file"),
    (FileNotFoundError(2, "No such file or directory", "/data/in.txt"), "/data/in.txt: no such file or folder"),
    (OSError(28, "No space left on device"), "no space left"),
])
def test_path_errors_while_running_are_one_line(exc, says, monkeypatch, capsys):
    _failing(monkeypatch, exc)
    _one_line_error(["tasks"], capsys, f"hwm tasks: error: {says}")


def test_a_bug_is_one_line_and_its_traceback_needs_verbose(monkeypatch, capsys):
    _failing(monkeypatch, TypeError("unsupported operand type(s) for +: 'int' and 'str'"))
    rc, err = _run(["tasks"], capsys)
    assert rc == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "hwm tasks: internal error" in err and "TypeError: unsupported operand" in err
    assert "hwm --verbose tasks" in err
    rc, err = _run(["--verbose", "tasks"], capsys)
    assert rc == 1 and "Traceback" in err and "in boom" in err
    assert err.strip().splitlines()[-1].startswith("hwm tasks: internal error")


def test_a_bug_in_an_argument_type_is_one_line_too(monkeypatch, capsys):
    from hwm.cli import sim

    def broken_register(sub):
        sub.add_parser("sim").add_argument("--seed", type=lambda text: {}[text])  # KeyError: not a ValueError

    monkeypatch.setattr(sim, "register", broken_register)
    rc, err = _run(["sim", "--seed", "3"], capsys)
    assert rc == 1 and "internal error" in err and "KeyError" in err and "Traceback" not in err, err


def test_an_interrupt_is_130(monkeypatch, capsys):
    _failing(monkeypatch, KeyboardInterrupt())
    rc, err = _run(["tasks"], capsys)
    assert rc == 130 and err.strip() == "hwm tasks: interrupted"


def test_parse_errors_are_one_line_without_usage(capsys):
    line = _one_line_error(["sim", "--bogus"], capsys, "unrecognized arguments: --bogus")
    assert "usage" not in line
    _one_line_error(["sim", "--plan", "nope"], capsys, "--plan: invalid choice: 'nope'")
    _one_line_error(["sim", "--seed"], capsys, "--seed: expected one argument")
    _one_line_error(["nosuch"], capsys, "invalid choice: 'nosuch'")
    _one_line_error(["sim", "--seed", "\udcff"], capsys, "--seed '\\udcff': not a whole number")  # non-UTF-8 argv


def test_good_values_still_run(capsys):
    assert _run(["plan", "--task", "loho/t1", "--drop", "0.2", "--seed", "3", "--quiet"], capsys)[0] == 0
    assert _run(["random", "--seed", "3", "--min-steps", "2", "--max-steps", "4"], capsys)[0] == 0


# ------------------------------------------------------------------------------------------ every option


def _commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    """(argv prefix, parser) of every command that runs something (has ``func``), nested ones included."""
    if "func" in parser._defaults:
        yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, (*prefix, name))


def _valuable(action: argparse.Action) -> bool:
    """An action that takes a value (not --help, a flag, --version or a subcommand)."""
    return action.nargs != 0 and not isinstance(action, argparse._SubParsersAction | argparse._HelpAction |
                                                 argparse._VersionAction)


def _good(action: argparse.Action, tmp: Path) -> list[str]:
    """A value the action accepts, as argv items."""
    t = action.type
    if action.choices:
        value = str(next(iter(action.choices)))
    elif isinstance(t, types.PathType):
        value = {"file": str(tmp / "input.txt"), "path": str(tmp / "input.txt"), "dir": str(tmp),
                 "out-file": str(tmp / "out.file"), "out-dir": str(tmp / "out")}[t.kind]
    elif isinstance(t, types.IntRange):
        value = str(max(t.lo or 0, 1))
    elif isinstance(t, types.FloatRange):
        value = str(0.5 if t.hi is None or t.hi >= 0.5 else t.hi)
    elif action.dest == "task":
        value = "loho/t1"
    else:
        value = "x"
    return [value] * (action.nargs if isinstance(action.nargs, int) else 1)


def _must_refuse(action: argparse.Action, tmp: Path) -> list[str]:
    """Values the action's type must refuse (derived from the type, so a type that lets one through fails)."""
    t = action.type
    out = ["", "\0"] if isinstance(t, types.PathType) else [""]
    if isinstance(t, types.IntRange):
        out += ["nan", "1.5", "abc", "1e3", "9" * 5000]
        out += [str(t.lo - 1)] if t.lo is not None else []
        out += [str(t.hi + 1)] if t.hi is not None else []
    elif isinstance(t, types.FloatRange):
        out += ["nan", "inf", "-inf", "1e999", "abc"]
        out += [str(t.lo - 1)] if t.lo is not None else []
        out += [str(t.lo)] if t.lo is not None and t.lo_open else []
        out += [str(t.hi + 1)] if t.hi is not None else []
    elif isinstance(t, types.FloatList):
        out = ["nan", "0.1,nan", "abc"]
    elif isinstance(t, types.PathType):
        missing, under_a_file = str(tmp / "missing" / "x"), str(tmp / "input.txt" / "x")
        out += {"file": [missing, str(tmp)], "dir": [missing, str(tmp / "input.txt")], "path": [missing],
                "out-file": [str(tmp), under_a_file, "/proc/x/y"],
                "out-dir": [str(tmp / "input.txt"), under_a_file, "/proc/x/y"]}[t.kind]
    elif t is types.plan_text:
        out += ["@", "@\0"]  # the file itself is read when the command starts
    elif t is types.episode_list:
        out += ["5-2", "-1", "a", "1,,2"]
    elif isinstance(t, types.ConfigSetting | types.Setting) or t is types.split_setting_type:
        out += ["noequals", "=1", "x=NaN", "x=Infinity", "x=-1e999"]
    elif action.choices:
        out += ["not-a-choice"]
    else:
        out = []  # free text (a task name, a suite): the command judges it
    return out


HOSTILE = ["-1", "0", "-0", "nan", "NaN", "inf", "-inf", "1e999", "1.5", "-5", str(2**64), "9" * 400, "", " ",
           "\t", "--", "-", "@", "@/no/such/file", "/no/such/dir", "/proc/x/y", "=", "5-2", "\udcff\udcfe",
           "é", "a" * 5000]


def _random_values(rng: random.Random, n: int) -> list[str]:
    alphabet = "0123456789-+.,:@/ \\eE\tnaiNfxé\udcff"  # no "=": a KEY=VALUE could import torch to be typed
    return ["".join(rng.choice(alphabet) for _ in range(rng.randint(1, 12))) for _ in range(n)]


@pytest.fixture
def stubbed(tmp_path, monkeypatch):
    """The parser with every command replaced by a stub that records its call (nothing trains or simulates)."""
    parser = build_parser()
    calls: list[argparse.Namespace] = []
    commands = list(_commands(parser))
    for _, p in commands:
        p.set_defaults(func=lambda args: calls.append(args) or 0)
    monkeypatch.setattr(hwm.cli, "build_parser", lambda: parser)
    (tmp_path / "input.txt").write_text("(pick butter_1 table)\n")
    (tmp_path / "undecodable.txt").write_bytes(b"\xff\xfe\xfa not UTF-8")
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / "manifest.json").write_text(json.dumps({"components": {}}))
    return commands, calls


def _base(parser: argparse.ArgumentParser, tmp: Path) -> dict[argparse.Action, list[str]]:
    """The options a command needs to run at all, with good values (the checkpoints: a folder with a manifest)."""
    out = {a: _good(a, tmp) for a in parser._actions if _valuable(a) and (a.required or not a.option_strings)
           and a.nargs != "?"}
    for a in parser._actions:
        if a.dest == "checkpoints":
            out[a] = [str(tmp / "ckpt")]
    return out


def _argv(prefix, base: dict, action=None, values: list[str] | None = None) -> list[str]:
    argv = list(prefix)
    for a, v in {**base, **({action: values} if action is not None else {})}.items():
        argv += ([a.option_strings[0]] if a.option_strings else []) + v
    return argv


def test_no_option_takes_an_unchecked_number_or_path():
    """Numbers and paths go through the shared types of hwm/cli/args.py, which refuse bad values."""
    loose = [f"{' '.join(prefix)} {a.option_strings or a.dest}" for prefix, p in _commands(build_parser())
             for a in p._actions if a.type in (int, float, Path)]
    assert loose == []


def test_every_option_refuses_hostile_values_in_one_line(stubbed, tmp_path, capsys):
    commands, calls = stubbed
    rng = random.Random(39)
    checked = refused = 0
    for prefix, parser in commands:
        base = _base(parser, tmp_path)
        rc, err = _run(_argv(prefix, base), capsys)
        assert rc == 0 and calls and "Traceback" not in err, (prefix, rc, err)  # the harness itself is sound
        calls.clear()
        for action in (a for a in parser._actions if _valuable(a)):
            must = _must_refuse(action, tmp_path)
            n = action.nargs if isinstance(action.nargs, int) else 1
            for value in [*must, *HOSTILE, *_random_values(rng, 4), str(tmp_path / "undecodable.txt")]:
                argv = _argv(prefix, base, action, [value] * n)
                rc, err = _run(argv, capsys)
                checked += 1
                assert rc in (0, 2) and "Traceback" not in err, (argv, rc, err)
                if rc == 2:
                    refused += 1
                    lines = err.strip().splitlines()
                    assert len(lines) == 1 and lines[0].startswith("hwm") and ": error: " in lines[0], (argv, err)
                elif value in must:
                    pytest.fail(f"{' '.join(argv)!r} was accepted")
                else:
                    assert calls, argv  # exit 0 means the command ran
                calls.clear()
    assert checked > 3000 and refused > checked // 2, (checked, refused)


def test_the_default_checkpoints_are_found_from_any_folder_of_a_clone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert Path(types.default_checkpoints()) == ROOT / "checkpoints" / "tiny"
    (tmp_path / "checkpoints" / "tiny").mkdir(parents=True)  # the working directory's own folder comes first
    assert types.default_checkpoints() == "checkpoints/tiny"
