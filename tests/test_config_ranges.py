"""Config fields declare their valid range next to the field (hwm.configs.ranged); every config checks its fields
(type, finite numbers, range) when it is built: presets, overrides, recipes, checkpoints and the Python API alike.
Also the other library checks of bad values: seeds, the LWM search's settings, the robustness eval's dropout."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hwm.configs import (
    SEED_MAX,
    Checked,
    ConfigError,
    Range,
    apply_overrides,
    bounds,
    check_value,
    describe,
    field_range,
    ranged,
    undocumented,
)
from hwm.errors import HwmError
from hwm.models.registry import CONFIG_MODULES, config_module

ROOT = Path(__file__).resolve().parents[1]


def _part_classes() -> list[type]:
    out: list[type] = []
    for model in CONFIG_MODULES:
        module = config_module(model)
        out += [type(cfg) for cfg in module.config_parts(module.PRESET_NAMES[0]).values()]
    return out


def _outside(rng: Range) -> list[float]:
    """Values just outside ``rng``."""
    out = []
    if rng.lo is not None:
        out.append(rng.lo if rng.lo_open else rng.lo - 1)
    if rng.hi is not None:
        out.append(rng.hi if rng.hi_open else rng.hi + 1)
    return out


def test_every_config_part_checks_its_fields_when_built():
    for cls in _part_classes():
        assert issubclass(cls, Checked), cls
        assert undocumented(cls) == [], cls  # a ranged field keeps its attribute docstring


@pytest.mark.parametrize("model", list(CONFIG_MODULES))
def test_every_declared_range_is_enforced(model):
    module = config_module(model)
    checked = 0
    for cfg in module.config_parts(module.PRESET_NAMES[0]).values():
        cls = type(cfg)
        for f in dataclasses.fields(cls):
            rng = field_range(cls, f.name)
            if rng is None:
                continue
            for bad in _outside(rng):
                value = [int(bad)] if isinstance(getattr(cfg, f.name), list) else bad
                with pytest.raises(ConfigError, match=re.escape(f"{cls.__name__}.{f.name} must be {rng}")):
                    dataclasses.replace(cfg, **{f.name: value})
                checked += 1
    assert checked >= 5, model


def test_the_message_names_the_field_the_range_and_the_value():
    from hwm.models.vla.configuration_vla import VlaTrainingConfig, config_parts

    with pytest.raises(ConfigError, match=r"^VlaTrainingConfig\.steps must be >= 1, got -5$"):
        VlaTrainingConfig(steps=-5)
    for override, says in [({"steps": -5}, "steps must be >= 1, got -5"),
                           ({"batch_size": 0}, "batch_size must be >= 1, got 0"),
                           ({"lr": -1}, "lr must be > 0, got -1"),
                           ({"warmup_steps": -1}, "warmup_steps must be >= 0"),
                           ({"ema_decay": 1.0}, r"ema_decay must be in \[0, 1\), got 1.0"),
                           ({"color_jitter": 1.5}, r"color_jitter must be in \[0, 1\]"),
                           ({"seed": -1}, "seed must be in"),
                           ({"num_denoise_steps": 0}, "num_denoise_steps must be >= 1"),
                           ({"n_action_steps": 99}, "n_action_steps must be in"),  # more than chunk_size
                           ({"conv_channels": [8, 0, 8]}, r"conv_channels must be >= 1 \(every item\)"),
                           ({"shift_pixels": [2, -1]}, "shift_pixels must be >= 0")]:
        with pytest.raises(HwmError, match=says):
            config_parts("tiny", **override)


def test_nan_and_infinity_are_refused_in_every_float_field():
    from hwm.models.vwm.configuration_vwm import config_parts

    for value in (math.nan, math.inf, -math.inf):
        with pytest.raises(ConfigError, match="lr must be a finite number"):
            config_parts("micro", lr=value)
    from hwm.models.vla.configuration_vla import VlaTrainingConfig

    with pytest.raises(ConfigError, match="primitive_weights must be a finite number"):
        VlaTrainingConfig(primitive_weights={"pick butter_1": math.nan})


def test_wrong_types_from_the_python_api_are_refused_not_a_type_error():
    from hwm.models.encoder.configuration_encoder import EncoderConfig, EncoderTrainingConfig
    from hwm.models.vla.configuration_vla import VlaConfig, VlaTrainingConfig

    with pytest.raises(ConfigError, match=r"VlaTrainingConfig\.steps takes int, got '5'"):
        VlaTrainingConfig(steps="5")
    with pytest.raises(ConfigError, match="takes int, got 2.5"):
        VlaTrainingConfig(batch_size=2.5)
    with pytest.raises(ConfigError, match="film_text takes bool, got 1"):
        VlaConfig(film_text=1)
    with pytest.raises(ConfigError, match=r"conv_channels takes list\[int\]"):
        VlaConfig(conv_channels=[8, "16"])
    with pytest.raises(ConfigError, match="patch_size must be >= 1, got 0"):  # before image_size % patch_size
        EncoderConfig(patch_size=0)
    assert EncoderTrainingConfig(lr=1).lr == 1  # an int is a float
    assert EncoderTrainingConfig(steps=0).steps == 0  # 0 steps: a pretrained encoder is used as is


def test_steps_on_the_command_line_are_range_checked(capsys):
    from hwm.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["train", "lwm", "--traces", str(ROOT), "--set", "steps=-5"])
    err = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and len(err.splitlines()) == 1, err
    assert "--set steps=-5" in err and "steps must be >= 1, got -5" in err


def test_every_preset_and_every_shipped_checkpoint_config_validates():
    for model in CONFIG_MODULES:
        module = config_module(model)
        for name in module.PRESET_NAMES:
            module.config_parts(name)
    kinds = {"encoder": "encoder", "lwm": "lwm", "state_estimator": "state", "vwm": "vwm", "vwm_pixel": "vwm-pixel",
             "vla": "vla"}
    folders = sorted((ROOT / "checkpoints" / "tiny").glob("*/config.json"))
    assert len(folders) == 10
    for path in folders:
        d = json.loads(path.read_text())
        assert d["format_version"] == 2, path
        module = config_module(kinds[d["type"]])
        classes = getattr(module, "CLASSES", None) or module.PART_CLASSES
        for part, cls in classes.items():
            cls(**d.get(part, {}))


def test_the_reference_shows_each_range():
    from hwm.models.lwm.configuration_lwm import config_parts

    rows = {name: doc for name, _, _, doc in describe(config_parts("tiny")["training"])}
    assert rows["steps"] == "Optimizer steps. Must be >= 1."
    assert rows["lr"].endswith("Must be > 0.")
    assert rows["seed"].endswith(f"Must be in [0, {SEED_MAX}].")
    assert "Must be" not in {n: d for n, _, _, d in describe(config_parts("tiny")["model"])}["style"]


def test_ranges_print_as_written():
    assert str(Range(1)) == ">= 1" and str(Range(0, lo_open=True)) == "> 0"
    assert str(Range(0, 1)) == "in [0, 1]" and str(Range(0, 1, hi_open=True)) == "in [0, 1)"
    assert str(Range(hi=0.5)) == "<= 0.5" and str(Range(0.0, 2.5)) == "in [0, 2.5]"


def test_a_plain_dataclass_is_checked_when_overridden_and_check_value_names_unknown_fields():
    @dataclasses.dataclass
    class Plain:
        width: int = ranged(4, lo=1)
        sizes: list[int] = dataclasses.field(default_factory=lambda: [1], metadata=bounds(lo=1))

    assert apply_overrides(Plain(), {"width": "8"}).width == 8
    with pytest.raises(ConfigError, match=r"Plain\.width must be >= 1, got 0"):
        apply_overrides(Plain(), {"width": 0})
    with pytest.raises(ConfigError, match="every item"):
        apply_overrides(Plain(), {"sizes": [1, 0]})
    with pytest.raises(ConfigError, match="did you mean width"):
        check_value(Plain, "widht", 3)


# ------------------------------------------------------------------------------------------------ search settings


@pytest.mark.parametrize(("field", "value", "says"), [
    ("beam_width", 0, "beam_width must be >= 1, got 0"), ("proposals", 0, "proposals must be >= 1"),
    ("temperature", -0.5, "temperature must be >= 0"), ("temperature", math.nan, "temperature must be a finite"),
    ("best_of", 0, "best_of must be >= 1"), ("restarts", -1, "restarts must be >= 0"),
    ("expansions", 0, "expansions must be >= 1"), ("seed", -1, "seed must be >= 0"),
    ("proposals", 2.5, "proposals takes int, got 2.5"), ("verifier", "yes", "verifier takes bool"),
])
def test_search_settings_are_checked(field, value, says):
    from hwm.models.lwm.search_config import SearchConfig

    with pytest.raises(ConfigError, match=rf"SearchConfig\.{says}"):
        SearchConfig(**{field: value})


def test_search_config_needs_no_torch_and_the_old_import_still_works():
    code = ("import sys; from hwm.models.lwm.search_config import SearchConfig; SearchConfig.greedy(); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
    from hwm.models.lwm.search_config import SearchConfig
    from hwm.models.lwm.search_lwm import SearchConfig as Reexported

    assert Reexported is SearchConfig
    assert SearchConfig.greedy().temperature == 0.0  # greedy decoding: 0 is in range
    with pytest.raises(HwmError, match="strategy must be 'beam' or 'best-first'"):
        SearchConfig(strategy="astar")


# ------------------------------------------------------------------------------------------------ seeds, dropout


def test_a_seed_outside_its_range_is_an_hwm_error_and_still_a_value_error():
    from hwm import seeds

    assert seeds.check_range(seeds.EVAL.start, "eval") == seeds.EVAL.start
    for seed, split, says in [(5, "eval", "outside the eval range"), (-1, "train", "outside the train range"),
                              (1.5, "train", "a whole number"), (0, "holdout", "unknown seed split")]:
        with pytest.raises(seeds.SeedError, match=says) as err:
            seeds.check_range(seed, split)
        assert isinstance(err.value, HwmError) and isinstance(err.value, ValueError)


@pytest.mark.parametrize("fraction", [math.nan, math.inf, -0.1, 1.5, "0.5", True])
def test_drop_atoms_refuses_a_fraction_outside_0_1(fraction):
    from hwm.evaluation.lwm import drop_atoms
    from hwm.logic.core import Atom

    state = frozenset({Atom("handempty"), Atom("open", ("drawer_1",))})
    with pytest.raises(HwmError, match=r"fraction must be a number in \[0, 1\]"):
        drop_atoms(state, fraction, 0)
    assert drop_atoms(state, 1, 0) == frozenset() and drop_atoms(state, 0.0, 0) == state
