from hwm.cli import main


def test_help_lists_commands(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    for cmd in ("tasks", "plan", "check", "random"):
        assert cmd in out


def test_plan_prints_a_valid_five_step_plan(capsys):
    assert main(["plan", "--task", "loho/t1"]) == 0
    out = capsys.readouterr().out
    assert "5 steps (optimal)" in out and "symbolic check: valid" in out
    assert "X5 (closed drawer_1)" in out


def test_check_reports_failing_step(capsys):
    rc = main(["check", "--task", "loho/t1", "--plan", "(pick butter_1 table) (pick butter_2 table)"])
    assert rc == 1
    assert "step 2 (pick butter_2 table)" in capsys.readouterr().out


def test_bad_input_is_an_error_not_a_traceback(capsys):
    assert main(["plan", "--task", "loho/t9"]) == 2
    assert "unknown task" in capsys.readouterr().err
    assert main(["check", "--task", "loho/t1", "--plan", "(pick buter_1 table)"]) == 2
    assert "did you mean 'butter_1'" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------- conventions
import dataclasses  # noqa: E402
import logging  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import types  # noqa: E402

import pytest  # noqa: E402

from hwm.cli import build_parser  # noqa: E402
from hwm.cli.args import default_threads, typed_overrides  # noqa: E402
from hwm.configs import ConfigError  # noqa: E402

HEAVY = ("torch", "mujoco", "transformers", "matplotlib")


def test_building_the_parser_imports_nothing_heavy():
    code = ("import sys, hwm.cli; hwm.cli.build_parser(); "
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def _help(*argv) -> str:
    with pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--help"])
    return ""


def test_every_set_option_points_to_config_show(capsys):
    for model in ("lwm", "vwm", "vwm-pixel", "encoder", "state"):
        _help("train", model)
        out = " ".join(capsys.readouterr().out.split())
        assert f"hwm config show {model}" in out, model
        assert f"{default_threads()} here" in out  # --threads defaults to the cores


def test_inputs_are_required_not_lab_paths(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "vwm"])
    assert "--data" in capsys.readouterr().err
    args = build_parser().parse_args(["eval", "state", "--model", "m", "--data", "d"])
    assert args.threads == default_threads()


def test_benchmark_is_its_own_command(capsys):
    assert main(["benchmark", "--list"]) == 0
    assert "hwm" in capsys.readouterr().out
    args = build_parser().parse_args(["benchmark", "--methods", "expert"])
    assert args.methods == "expert" and args.workers == default_threads()


def test_eval_with_benchmark_flags_points_to_benchmark(capsys):
    for argv in (["eval", "--methods", "hwm"], ["eval", "--list"], ["eval", "--suite", "loho"]):
        with pytest.raises(SystemExit) as err:
            main(argv)
        assert err.value.code == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and "hwm benchmark" in lines[0], lines
    assert main(["eval"]) == 2
    assert "hwm benchmark" in capsys.readouterr().err


def test_eval_of_a_component_still_parses():
    args = build_parser().parse_args(["eval", "lwm", "--model", "m"])
    assert str(args.model) == "m" and args.func.__module__ == "hwm.cli.lwm"


@dataclasses.dataclass
class _FakeModel:
    width: int = 8
    """Hidden width."""
    dropout: float = 0.1
    """Dropout probability."""


@dataclasses.dataclass
class _FakeTraining:
    lr: float = 1e-3
    """Learning rate."""
    steps: int = 100
    """Optimizer steps."""
    cameras: list[str] = dataclasses.field(default_factory=lambda: ["agentview"])
    """Cameras | the policy sees."""


@pytest.fixture
def fake_model(monkeypatch):
    from hwm.models import registry

    module = types.ModuleType("hwm_fake_configuration")
    module.PRESET_NAMES = ("tiny", "big")
    module.config_parts = lambda preset: {"model": _FakeModel(width=8 if preset == "tiny" else 64),
                                          "training": _FakeTraining()}
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setitem(registry.CONFIG_MODULES, "fake", module.__name__)
    return "fake"


def test_config_show_lists_fields_types_values_and_docs(fake_model, capsys):
    assert main(["config", "show"]) == 0
    assert "fake" in capsys.readouterr().out
    assert main(["config", "show", fake_model, "--markdown"]) == 0
    out = capsys.readouterr().out
    assert "### fake: model (`_FakeModel`, preset `tiny`)" in out and "### fake: training" in out
    assert "| `width` | `int` | `8` | Hidden width. |" in out
    assert "| `cameras` | `list[str]` | `[\"agentview\"]` | Cameras \\| the policy sees. |" in out
    assert main(["config", "show", fake_model, "--preset", "big"]) == 0
    out = capsys.readouterr().out
    assert "width" in out and "64" in out and "Learning rate." in out
    assert main(["config", "show", fake_model, "--preset", "huge"]) == 2
    assert "choose from tiny, big" in capsys.readouterr().err
    assert main(["config", "show", "nope"]) == 2
    assert "unknown model" in capsys.readouterr().err


def test_set_values_are_typed_by_the_field(fake_model):
    out = typed_overrides(fake_model, "tiny", ["width=16", "lr=3e-4", "steps=5", "cameras=[\"wrist\"]"])
    assert out == {"width": 16, "lr": 3e-4, "steps": 5, "cameras": ["wrist"]}
    assert type(typed_overrides(fake_model, "tiny", ["dropout=0"])["dropout"]) is float
    with pytest.raises(ConfigError, match="takes int, got 'wide'"):
        typed_overrides(fake_model, "tiny", ["width=wide"])
    with pytest.raises(ConfigError, match="did you mean width"):
        typed_overrides(fake_model, "tiny", ["widht=3"])
    assert typed_overrides(fake_model, "tiny", []) == {}


def test_verbose_and_quiet_set_the_log_level(capsys):
    log = logging.getLogger("hwm")
    assert main(["--verbose", "tasks"]) == 0
    assert log.getEffectiveLevel() == logging.DEBUG
    assert main(["--quiet", "tasks"]) == 0
    assert log.getEffectiveLevel() == logging.WARNING
    assert main(["tasks"]) == 0
    assert log.getEffectiveLevel() == logging.INFO
    assert main(["plan", "--task", "loho/t1", "--quiet"]) == 0  # the command's own --quiet still works
    assert log.getEffectiveLevel() == logging.INFO


def test_the_config_reference_in_docs_is_current():
    """docs/config.md is generated: after changing a config field or its doc, run
    `hwm config reference > docs/config.md`."""
    from pathlib import Path

    from hwm.cli.config import reference

    path = Path(__file__).resolve().parents[1] / "docs" / "config.md"
    assert path.read_text() == reference(), "docs/config.md is stale: run `hwm config reference > docs/config.md`"


# ---------------------------------------------------------------------------------------- the LIBERO backend
@pytest.fixture
def without_libero(monkeypatch):
    """LIBERO's packages made unimportable, whether or not this venv has the extra."""
    import hwm.sim.libero.suite as suite

    for name in ("libero", "robosuite"):
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setattr(suite, "libero_available", lambda: False)


@pytest.mark.parametrize("argv", [
    ["sim", "--backend", "libero", "--task", "libero-loho/t1", "--expert"],
    ["sim", "--backend", "libero", "--steps", "3"],
    ["data", "generate", "--backend", "libero", "--tasks", "libero-loho/t1", "--episodes", "2", "--workers", "1"],
    ["benchmark", "--backend", "libero", "--methods", "expert", "--episodes", "1", "--workers", "1"],
])
def test_the_libero_backend_without_its_extra_is_one_line(argv, without_libero, tmp_path, capsys):
    out = ["--out", str(tmp_path / "ds")] if argv[0] in ("data", "benchmark") else []
    assert main([*argv, *out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "make setup-libero" in err and "Traceback" not in err
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("method", ["oracle-plan-goal", "hwm-retry"])
def test_the_benchmark_refuses_rows_that_need_the_builtin_simulator_in_libero(method, tmp_path, capsys):
    rc = main(["benchmark", "--backend", "libero", "--methods", f"expert,{method}", "--episodes", "1",
               "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and method in err and "built-in simulator" in err
    assert not (tmp_path / "b").exists()


def test_the_benchmark_takes_the_backends_own_suite_names(tmp_path, capsys):
    # A LIBERO task given to the built-in backend says where it belongs; a built-in suite given to LIBERO is unknown.
    assert main(["benchmark", "--methods", "expert", "--suite", "libero-loho/t1", "--out", str(tmp_path / "b")]) == 2
    assert "add `--backend libero`" in capsys.readouterr().err
    assert main(["benchmark", "--backend", "libero", "--methods", "expert", "--suite", "loho",
                 "--out", str(tmp_path / "b")]) == 2
    assert "loho" in capsys.readouterr().err


def test_hwm_tasks_lists_the_libero_tasks_or_says_how_to_get_them(monkeypatch, capsys):
    import hwm.sim.libero.suite as suite

    monkeypatch.setattr(suite, "libero_available", lambda: False)
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert "loho/t1" in out and "builtin" in out
    hint = [line for line in out.splitlines() if "libero-loho/t1" in line]
    assert len(hint) == 1 and "make setup-libero" in hint[0] and "pip install -e '.[libero]'" in hint[0]
    assert "libero-10/t1 ... t10, libero-loho/t1 ... t5" in hint[0]
    monkeypatch.setattr(suite, "libero_available", lambda: True)  # the rows need only the task files
    assert main(["tasks", "--suite", "libero-loho"]) == 0
    out = capsys.readouterr().out
    assert out.count("libero-loho/t") == 5 and "libero" in out and "make setup-libero" not in out


def test_libero_task_names_are_checked_without_the_extra(without_libero, capsys):
    from hwm.cli.args import SIM_BACKENDS
    from hwm.errors import TaskError
    from hwm.sim.backends import BACKENDS, get_backend

    assert SIM_BACKENDS == BACKENDS
    with pytest.raises(TaskError, match="unknown LIBERO task 'libero-loho/t9'.*libero-loho/t1"):
        get_backend("libero").load_task("libero-loho/t9")
    assert main(["sim", "--task", "libero-loho/t2", "--steps", "1"]) == 2  # the built-in simulator has no such task
    assert "add `--backend libero`" in capsys.readouterr().err
