"""The methods of the benchmark (the rows of the paper's Table 1, plus oracle rows), by name.

A method is built from a folder of trained components (``checkpoints/tiny`` by default)::

    lwm/               logical world model (CoT search)       hwm train lwm
    lwm-language/      the language-decomposition planner     hwm train lwm --set style=language
    ...                the visual world model, state estimator and policies (see their docs/ files)

Options: ``state="true"`` (or ``state=True``) plans from the simulator's true state instead of the estimated
one (the row that shows estimation errors), ``replan=True`` re-estimates and replans after each subtask; the
search's (SearchConfig), the runtime's (Method) and the policy's (VlaInferenceConfig) settings by field name.
:func:`build_method` checks every option's type and range before a component loads.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hwm.configs import check_value
from hwm.errors import HwmError
from hwm.models.lwm.search_config import SearchConfig
from hwm.models.vla.configuration_vla import VlaInferenceConfig
from hwm.runtime.components import ClassicalPlanner, ExpertPolicy, GroundTruthState
from hwm.runtime.controller import CHOICES, Method, check_choice

Builder = Callable[..., Method]
METHODS: dict[str, tuple[str, Builder]] = {}


def register(name: str, doc: str) -> Callable[[Builder], Builder]:
    def deco(fn: Builder) -> Builder:
        METHODS[name] = (doc, fn)
        return fn
    return deco


def component(root: str | Path, name: str) -> Path:
    path = Path(root) / name
    if not Path(root).is_dir():
        raise HwmError(f"the checkpoints folder {root} does not exist (the method needs its component {name!r}); "
                       "point --checkpoints at a folder of trained components")
    if not (path / "config.json").is_file():
        raise HwmError(f"component {name!r} not found at {path} (expected a saved model folder with config.json); "
                       "train it (see the README) or point --checkpoints at a folder that has it")
    return path


# The runtime plans once per episode, so it can afford the shortest of three searches (measured with `hwm eval
# lwm --search best_of=3`: LoHo optimality gap 22.9% against 51.1% for one search; median latency 11 s, not
# 1.8 s). Every extra step is one more subtask the policy can fail. `--set best_of=1` for the plain search.
RUNTIME_BEST_OF = 3
# And 8 proposals per beam, the search's default (with 4, the loho/t3 and t5 plans reached the goal in 26 of 40
# episodes, with 8 in 39 of 40). `--set proposals=4` for the planner of the earliest runtime rows.
RUNTIME_PROPOSALS = SearchConfig().proposals


SEARCH_KEYS = ("beam_width", "proposals", "temperature", "verifier", "use_judge", "seed", "restarts", "best_of")
METHOD_KEYS = ("replan", "replan_on", "replan_from", "completion_threshold", "completion_steps", "subtask_steps",
               "max_replans", "retry_after", "max_retries", "retry_from")
# How every guided VLA of the method acts: the fields of its inference config.
POLICY_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(VlaInferenceConfig))
OPTION_KEYS = ("state", *SEARCH_KEYS, *METHOD_KEYS, *POLICY_KEYS)
STATE_SOURCES = ("estimated", "true")  # the state option; a bool means "true" (True) or "estimated" (False)


def _search_options(opts: dict[str, Any]) -> dict[str, Any]:
    return {"best_of": RUNTIME_BEST_OF, "proposals": RUNTIME_PROPOSALS,
            **{k: opts[k] for k in SEARCH_KEYS if k in opts}}


def _method_options(opts: dict[str, Any]) -> dict[str, Any]:
    return {k: opts[k] for k in METHOD_KEYS if k in opts}


@register("expert", "classical planner on the true state + the scripted expert (upper bound)")
def _expert(root: str | Path, **opts: Any) -> Method:
    return Method("expert", GroundTruthState(), ClassicalPlanner(), None, ExpertPolicy(), **_method_options(opts))


@register("lwm-expert", "the logical world model's plan executed by the scripted expert (planner only)")
def _lwm_expert(root: str | Path, **opts: Any) -> Method:
    return Method("lwm-expert", _estimator(root, opts), _lwm(root, opts), None, ExpertPolicy(),
                  **_method_options(opts))


def _policy(root: str | Path, name: str, opts: dict[str, Any]) -> Any:
    from hwm.runtime.learned import VlaSubtaskPolicy

    enc = Path(root) / "encoder"
    return VlaSubtaskPolicy(component(root, name), enc if (enc / "config.json").is_file() else None,
                            inference={k: opts[k] for k in POLICY_KEYS if k in opts})


def _lwm(root: str | Path, opts: dict[str, Any]) -> Any:
    from hwm.runtime.planners import LwmPlanner

    return LwmPlanner(component(root, "lwm"), **_search_options(opts))


def _vwm(root: str | Path) -> Any:
    from hwm.runtime.learned import VwmSubgoal

    return VwmSubgoal(component(root, "vwm"), component(root, "encoder"))


@register("vla", "unguided VLA conditioned on the whole instruction (the paper's pi0.5 row)")
def _vla(root: str | Path, **opts: Any) -> Method:
    return Method("vla", GroundTruthState(), None, None, _policy(root, "vla-unguided", opts),
                  **_method_options(opts))


@register("llm-guided", "language-decomposition planner + language-guided VLA")
def _llm_guided(root: str | Path, **opts: Any) -> Method:
    from hwm.runtime.planners import LanguagePlanner

    return Method("llm-guided", _estimator(root, opts), LanguagePlanner(component(root, "lwm-language")), None,
                  _policy(root, "vla-language", opts), **_method_options(opts))


@register("logic-guided", "logical world model + logic-guided VLA (no visual world model)")
def _logic_guided(root: str | Path, **opts: Any) -> Method:
    return Method("logic-guided", _estimator(root, opts), _lwm(root, opts), None, _policy(root, "vla-logic", opts),
                  **_method_options(opts))


@register("hwm", "H-WM: logical world model + visual world model + H-WM VLA")
def _hwm(root: str | Path, **opts: Any) -> Method:
    return Method("hwm", _estimator(root, opts), _lwm(root, opts), _vwm(root), _policy(root, "vla-hwm", opts),
                  **_method_options(opts))


def _renamed(method: Method, name: str) -> Method:
    """``method`` as the row ``name`` (a variant of another row with other settings)."""
    method.name = name
    return method


@register("hwm-replan", "H-WM that re-estimates the state when a subtask ran out of steps and replans when it "
          "disagrees with the plan (not in the paper; = hwm with replan=true)")
def _hwm_replan(root: str | Path, **opts: Any) -> Method:
    return _renamed(_hwm(root, **{**opts, "replan": True}), "hwm-replan")


# hwm-retry: a subtask the completion head has not ended after 200 policy steps starts over from the episode's first
# pose (Method.retry_after). Chosen on VALID seeds (50 LoHo episodes, Q-Score / success): 87.9 / 56.0%
# against hwm's 83.6 / 54.0% and 83.6 / 48.0% with retry_from="start".
RUNTIME_RETRY = {"retry_after": 200, "retry_from": "home"}


@register("hwm-retry", "H-WM that starts a pick / take-out / open / close over from the episode's first pose when "
          "its completion head has not fired after 200 steps (not in the paper; = hwm with retry_after=200)")
def _hwm_retry(root: str | Path, **opts: Any) -> Method:
    return _renamed(_hwm(root, **{**RUNTIME_RETRY, **opts}), "hwm-retry")


# hwm-fast: the same H-WM with the settings of a real-time loop (docs/runtime.md#speed): the policy's passes
# compiled (compile), 5 Euler steps per chunk instead of 10, and one plan search instead of the best of three.
# On the shipped checkpoints the best of three never chose a later search's plan in 50 VALID LoHo episodes (3 of
# 79 loho-long ones), while its later searches, which may only return a shorter plan, took most of the planning.
RUNTIME_FAST = {"compile": True, "num_denoise_steps": 5, "best_of": 1}


@register("hwm-fast", "H-WM with the real-time settings: compiled policy, 5 Euler steps per chunk, one plan search "
          "(= hwm with compile=true, num_denoise_steps=5, best_of=1; needs a C++ compiler)")
def _hwm_fast(root: str | Path, **opts: Any) -> Method:
    return _renamed(_hwm(root, **{**RUNTIME_FAST, **opts}), "hwm-fast")


@register("hwm-pixel", "H-WM with pixel-level subgoals (the paper's Stable-Diffusion ablation)")
def _hwm_pixel(root: str | Path, **opts: Any) -> Method:
    from hwm.runtime.learned import PixelSubgoal

    return Method("hwm-pixel", _estimator(root, opts), _lwm(root, opts),
                  PixelSubgoal(component(root, "vwm-pixel"), component(root, "encoder")),
                  _policy(root, "vla-hwm", opts), **_method_options(opts))


@register("oracle-plan", "classical plan on the true state + visual world model + H-WM VLA")
def _oracle_plan(root: str | Path, **opts: Any) -> Method:
    return Method("oracle-plan", GroundTruthState(), ClassicalPlanner(), _vwm(root), _policy(root, "vla-hwm", opts),
                  **_method_options(opts))


@register("oracle-plan-goal", "classical plan + true subgoal features (expert twin) + H-WM VLA")
def _oracle_plan_goal(root: str | Path, **opts: Any) -> Method:
    from hwm.runtime.learned import TrueSubgoal

    return Method("oracle-plan-goal", GroundTruthState(), ClassicalPlanner(), TrueSubgoal(component(root, "encoder")),
                  _policy(root, "vla-hwm", opts), **_method_options(opts))


@register("oracle-plan-logic", "classical plan on the true state + logic-guided VLA")
def _oracle_plan_logic(root: str | Path, **opts: Any) -> Method:
    return Method("oracle-plan-logic", GroundTruthState(), ClassicalPlanner(), None, _policy(root, "vla-logic", opts),
                  **_method_options(opts))


def _true_state(opts: dict[str, Any]) -> bool:
    """Whether the ``state`` option asks for the simulator's true state: "true" / True, or "estimated" / False
    (a YAML or JSON ``true`` arrives as a bool, which once fell through to the estimate unnoticed)."""
    state = opts.get("state", "estimated")
    if isinstance(state, bool):
        return state
    if isinstance(state, str) and state in STATE_SOURCES:
        return state == "true"
    raise HwmError(f"method option state takes one of {', '.join(STATE_SOURCES)} (or a bool), got {state!r}")


def check_options(opts: dict[str, Any]) -> None:
    """Refuse an option of the wrong type or outside its range (the field's own check: SearchConfig, Method,
    VlaInferenceConfig), so that a bad value stops before any component loads."""
    _true_state(opts)
    SearchConfig(**_search_options(opts))
    for key, value in _method_options(opts).items():
        check_value(Method, key, value)
        if key in CHOICES:
            check_choice(key, value)
    VlaInferenceConfig(**{k: opts[k] for k in POLICY_KEYS if k in opts})


def _estimator(root: str | Path, opts: dict[str, Any]) -> Any:
    if _true_state(opts):
        return GroundTruthState()
    from hwm.runtime.learned import LearnedStateEstimator

    # The shipped encoder, not the path the estimator was trained with (which a fresh clone lacks).
    return LearnedStateEstimator(component(root, "state-estimator"), component(root, "encoder"))


def build_method(name: str, checkpoints: str | Path = "checkpoints/tiny", **opts: Any) -> Method:
    if name not in METHODS:
        raise HwmError(f"unknown method {name!r}; choose from {sorted(METHODS)}")
    unknown = sorted(set(opts) - set(OPTION_KEYS))
    if unknown:
        raise HwmError(f"unknown method option(s) {unknown}; known: {list(OPTION_KEYS)}")
    check_options(opts)
    if Path(checkpoints).exists():  # a method with no learned part (expert) needs no folder
        from hwm.runtime.checkpoints import open_checkpoints

        # A malformed manifest stops here; each component's files are checked against it as the component
        # loads (the models' loaders), so a corrupt file is an error, not a silent bad result.
        open_checkpoints(checkpoints)
    return METHODS[name][1](checkpoints, **opts)
