"""The runtime refuses bad settings itself (issue #39), so that the Python API and recipes get the command line's
clear errors: Method checks its fields when built, build_method every option before a component loads."""

from __future__ import annotations

import math

import pytest

from hwm.configs import ConfigError
from hwm.errors import HwmError
from hwm.runtime.components import ClassicalPlanner, ExpertPolicy, GroundTruthState
from hwm.runtime.controller import Method


def _method(**kw) -> Method:
    return Method("m", GroundTruthState(), ClassicalPlanner(), None, ExpertPolicy(), **kw)


@pytest.mark.parametrize(("field", "value", "says"), [
    ("subtask_steps", 0, "subtask_steps must be >= 1, got 0"),
    ("subtask_steps", -5, "subtask_steps must be >= 1, got -5"),
    ("completion_steps", 0, "completion_steps must be >= 1, got 0"),
    ("completion_threshold", 1.5, r"completion_threshold must be in \[0, 1\], got 1.5"),
    ("completion_threshold", -0.1, r"completion_threshold must be in \[0, 1\]"),
    ("completion_threshold", math.nan, "completion_threshold must be a finite number, got nan"),
    ("max_replans", -1, "max_replans must be >= 0, got -1"),
    ("retry_after", -1, "retry_after must be >= 0"),
    ("max_retries", -1, "max_retries must be >= 0"),
    ("subtask_steps", "400", "subtask_steps takes int, got '400'"),
    ("subtask_steps", 2.5, "subtask_steps takes int, got 2.5"),
    ("completion_threshold", "0.5", "completion_threshold takes float"),
    ("replan", "true", "replan takes bool, got 'true'"),
    ("replan", 1, "replan takes bool, got 1"),
])
def test_method_refuses_a_bad_setting_naming_the_field_and_value(field, value, says):
    with pytest.raises(ConfigError, match=rf"^Method\.{says}"):
        _method(**{field: value})


def test_method_refuses_an_unknown_choice_and_takes_the_edges_of_each_range():
    for field in ("replan_on", "replan_from", "retry_from"):
        with pytest.raises(HwmError, match=rf"Method\.{field} must be one of .*, got 'elsewhere'"):
            _method(**{field: "elsewhere"})
    m = _method(completion_threshold=1, completion_steps=1, subtask_steps=1, max_replans=0, retry_after=0)
    assert m.completion_threshold == 1 and m.subtask_steps == 1
    assert _method(completion_threshold=0.0).completion_threshold == 0.0


@pytest.mark.parametrize(("option", "says"), [
    ({"subtask_steps": 0}, r"Method\.subtask_steps must be >= 1"),
    ({"completion_threshold": 2.0}, r"Method\.completion_threshold must be in \[0, 1\]"),
    ({"replan": "yes"}, r"Method\.replan takes bool"),
    ({"replan_on": "never"}, r"Method\.replan_on must be one of"),
    ({"beam_width": 0}, r"SearchConfig\.beam_width must be >= 1"),
    ({"proposals": "8"}, r"SearchConfig\.proposals takes int"),
    ({"temperature": math.inf}, r"SearchConfig\.temperature must be a finite number"),
    ({"n_action_steps": 0}, r"VlaInferenceConfig\.n_action_steps must be >= 1"),
    ({"num_denoise_steps": 2.5}, r"VlaInferenceConfig\.num_denoise_steps takes int"),
    ({"state": "maybe"}, "state takes one of estimated, true"),
    ({"state": 1}, "state takes one of estimated, true"),
])
def test_build_method_refuses_a_bad_option_before_anything_loads(option, says, tmp_path):
    from hwm.runtime.methods import build_method

    # an empty folder: the options are refused before any component is looked for
    with pytest.raises(HwmError, match=says):
        build_method("hwm", tmp_path / "none", **option)


def test_a_boolean_state_option_is_the_true_or_the_estimated_state(tmp_path):
    from hwm.runtime.methods import _estimator, build_method

    assert isinstance(_estimator(tmp_path, {"state": True}), GroundTruthState)
    assert isinstance(_estimator(tmp_path, {"state": "true"}), GroundTruthState)
    for estimated in (False, "estimated"):  # the learned estimator: its folder is looked for
        with pytest.raises(HwmError, match="does not exist"):
            _estimator(tmp_path / "none", {"state": estimated})
    method = build_method("expert", tmp_path / "none", state=True, subtask_steps=400, replan=True)
    assert method.subtask_steps == 400 and method.replan is True
