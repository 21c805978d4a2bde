"""Task files: YAML data describing a symbolic problem plus what the simulator needs.

A task file has: ``name``, ``scene`` (a simulator scene), ``instruction`` (natural language),
``objects`` (type -> names), ``init`` and ``goal`` (canonical atoms), an optional
``reference_plan`` (canonical actions; the order the Q-Score follows), ``plan_length`` (the number of
steps of an optimal plan), an optional ``layout`` (object -> table region hint, e.g. ``front``) and an optional
``domain`` (a built-in PDDL domain of ``hwm/logic/assets``: ``tabletop``, the default, or ``libero``, which adds a
stove to turn on).

Loading checks every field's type, then the task's consistency: no two mutually exclusive atoms
(:mod:`hwm.logic.invariants`) in the init or in the goal, a non-empty goal, a ``plan_length`` that fits
the goal and the reference plan. Errors are one line naming the file, line and atoms at fault; a goal
that already holds at the start is only a warning.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from hwm.errors import HwmError, TaskError
from hwm.logic.codec import format_state, is_name, parse_action_ref, parse_atom
from hwm.logic.core import Atom, Domain, GroundAction, Problem
from hwm.logic.invariants import first_conflict
from hwm.logic.pddl_io import DEFAULT_DOMAIN, builtin_domain, builtin_domains
from hwm.logic.validate import check_atoms, check_plan

log = logging.getLogger(__name__)

SUITE_DIR = "suite"
REQUIRED = ("name", "scene", "instruction", "objects", "init", "goal")
OPTIONAL = ("reference_plan", "plan_length", "layout", "description", "domain")
LAYOUT_REGIONS = ("front", "back", "left", "right", "center")


class _Str(str):
    """A string that remembers the YAML line it came from."""

    line: int = 0


class _Loader(yaml.SafeLoader):
    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        # PyYAML keeps the last of two equal keys; a task with two ``goal:`` would lose one silently.
        seen: dict[str, int] = {}
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode):
                line = key_node.start_mark.line + 1
                if key_node.value in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {key_node.value!r} given twice (first at line "
                        f"{seen[key_node.value]})", key_node.start_mark)
                seen[key_node.value] = line
        return super().construct_mapping(node, deep)


def _construct_str(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> Any:
    value = loader.construct_scalar(node)
    s = _Str(value)
    s.line = node.start_mark.line + 1
    return s


_Loader.add_constructor("tag:yaml.org,2002:str", _construct_str)


@dataclass(frozen=True)
class TaskSpec:
    name: str
    scene: str
    instruction: str
    objects: dict[str, str]  # name -> type
    init: frozenset[Atom]
    goal: frozenset[Atom]
    reference_plan: tuple[tuple[str, tuple[str, ...]], ...] = ()
    plan_length: int | None = None
    layout: dict[str, str] = field(default_factory=dict)
    source: str = "<task>"
    domain_name: str = "tabletop"

    @property
    def suite(self) -> str:
        return self.name.split("/", 1)[0] if "/" in self.name else ""

    @property
    def movables(self) -> list[str]:
        return self.problem().objects_of("movable")

    def problem(self, domain: Domain | None = None) -> Problem:
        return Problem(domain or builtin_domain(self.domain_name), dict(self.objects), self.init,
                       self.goal, name=self.name)

    def reference_actions(self, problem: Problem | None = None) -> list[GroundAction]:
        problem = problem or self.problem()
        return [problem.action(n, a) for n, a in self.reference_plan]

    def plan_actions(self, problem: Problem | None = None) -> list[GroundAction]:
        """The reference plan when the task gives one, else the classical planner's optimal plan."""
        problem = problem or self.problem()
        if self.reference_plan:
            return self.reference_actions(problem)
        from hwm.logic.planner import plan

        return list(plan(problem).actions)


def _where(source: str, *values: object) -> str:
    """``source:line`` of the first value that knows its YAML line, else ``source``."""
    for value in values:
        line = getattr(value, "line", 0)
        if line:
            return f"{source}:{line}"
    return source


# ----------------------------------------------------------------------------- field types
def _describe(value: object) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):  # YAML reads yes/no/true/false as booleans
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {str(value)!r}"
    if isinstance(value, int | float):
        return f"{type(value).__name__} {value}"
    return {list: "a list", dict: "a mapping"}.get(type(value), f"a {type(value).__name__}")


# A bad part of a field: (path such as ``objects.movable`` or ``init[2]``, what it must be, what it is,
# the nearest YAML value that knows its line: the part itself, else its key).
_Bad = tuple[str, str, object, object]
_Check = Callable[[str, object, object], "_Bad | None"]


def _text(path: str, value: object, anchor: object) -> _Bad | None:
    if not isinstance(value, str) or not value.strip():
        return path, "a non-empty string", value, anchor
    return None


def _texts(what: str) -> _Check:
    def check(path: str, value: object, anchor: object) -> _Bad | None:
        if not isinstance(value, list):
            return path, f"a list of {what}", value, anchor
        for i, item in enumerate(value):
            if not isinstance(item, str):
                return f"{path}[{i + 1}]", f"one of {what}", item, anchor
        return None
    return check


def _count(path: str, value: object, anchor: object) -> _Bad | None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        return path, "a non-negative integer", value, anchor
    return None


def _mapping(what: str, item: _Check) -> _Check:
    def check(path: str, value: object, anchor: object) -> _Bad | None:
        if not isinstance(value, dict):
            return path, f"a mapping {what}", value, anchor
        for key, sub in value.items():
            if not isinstance(key, str):
                return path, f"a mapping {what} (its keys are names)", key, anchor
            bad = item(f"{path}.{key}", sub, key)
            if bad:
                return bad
        return None
    return check


# The type of every field, checked before anything is read from it.
FIELD_TYPES: dict[str, _Check] = {
    "name": _text,
    "scene": _text,
    "instruction": _text,
    "description": _text,
    "objects": _mapping("from a type to a list of object names", _texts("object names")),
    "init": _texts("atoms like (on butter_1 table)"),
    "goal": _texts("atoms like (on butter_1 table)"),
    "reference_plan": _texts("actions like (pick butter_1 table)"),
    "plan_length": _count,
    "layout": _mapping("from an object to a region", _text),
    "domain": _text,
}


def _check_types(data: dict[Any, Any], source: str) -> None:
    for key, value in data.items():
        bad = FIELD_TYPES[key](str(key), value, key)
        if bad:
            path, expected, found, anchor = bad
            raise TaskError(f"{_where(source, found, anchor)}: field {path} must be {expected}, "
                            f"got {_describe(found)}")


# ----------------------------------------------------------------------------- the task
def parse_task(data: Any, source: str = "<task>", domain: Domain | None = None) -> TaskSpec:
    """Build and check a :class:`TaskSpec` from parsed YAML (errors name ``source`` and line).

    ``domain`` overrides the file's ``domain`` key (default: the built-in tabletop domain)."""
    if not isinstance(data, dict):
        raise TaskError(f"{source}: a task file must be a mapping with keys {', '.join(REQUIRED)}")
    unknown = sorted((k for k in data if k not in REQUIRED + OPTIONAL), key=str)
    if unknown:
        raise TaskError(f"{_where(source, unknown[0])}: unknown key {unknown[0]!r}")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise TaskError(f"{source}: missing key(s) {', '.join(missing)}")
    # An optional key with nothing after it (``layout:``) means the same as leaving it out.
    data = {k: v for k, v in data.items() if not (v is None and k in OPTIONAL)}
    _check_types(data, source)
    keys = {str(k): k for k in data}  # the keys remember their lines
    if domain is None:
        try:
            domain = builtin_domain(str(data.get("domain", DEFAULT_DOMAIN)))
        except HwmError as err:
            raise TaskError(f"{_where(source, keys['domain'])}: {err}; the built-in domains are "
                            f"{', '.join(builtin_domains())}") from None

    objects: dict[str, str] = {}
    for typ, names in data["objects"].items():
        if typ not in domain.types:
            raise TaskError(
                f"{_where(source, typ)}: unknown type {typ!r}; the domain has {sorted(domain.types)}"
            )
        for obj in names:
            if not is_name(obj):
                raise TaskError(f"{_where(source, obj, typ)}: object name {str(obj)!r} is not a valid name "
                                "(lower case: [a-z][a-z0-9_-]*)")
            if obj in objects:
                raise TaskError(f"{_where(source, obj)}: object {obj!r} declared twice")
            objects[str(obj)] = str(typ)
    problem = Problem(domain, objects, frozenset(), frozenset(), name=str(data["name"]))

    def atoms(key: str) -> frozenset[Atom]:
        lines: dict[Atom, object] = {}
        for text in data[key]:
            try:
                atom = parse_atom(str(text))
                check_atoms(problem, [atom], key)
            except HwmError as err:
                raise TaskError(f"{_where(source, text)}: {err}") from None
            if atom in lines:
                raise TaskError(f"{_where(source, text)}: {key}: {atom} listed twice")
            lines[atom] = text
        # Mutually exclusive atoms together: the planner would plan through the contradiction.
        conflict = first_conflict(lines, domain)
        if conflict:
            last = max((lines[a] for a in conflict.atoms), key=lambda t: getattr(t, "line", 0))
            raise TaskError(f"{_where(source, last)}: {key}: {conflict}")
        return frozenset(lines)

    init, goal = atoms("init"), atoms("goal")
    if not goal:
        # An empty goal holds everywhere: a "valid" 0-step plan that asks nothing of the robot.
        raise TaskError(f"{_where(source, keys['goal'])}: goal is empty: give at least one atom to reach")
    plan: list[tuple[str, tuple[str, ...]]] = []
    for text in data.get("reference_plan", []):
        try:
            ref = parse_action_ref(str(text))
            problem.action(*ref)
        except HwmError as err:
            raise TaskError(f"{_where(source, text)}: reference_plan: {err}") from None
        plan.append(ref)
    for obj, region in data.get("layout", {}).items():
        if obj not in objects:
            raise TaskError(f"{_where(source, obj)}: layout names unknown object {obj!r}")
        if region not in LAYOUT_REGIONS:
            raise TaskError(f"{_where(source, region)}: layout region must be one of {LAYOUT_REGIONS}")
    layout = {str(k): str(v) for k, v in data.get("layout", {}).items()}
    length: int | None = data.get("plan_length")
    at_start = goal <= init
    if length is not None:
        where = _where(source, keys["plan_length"])
        if length == 0 and not at_start:
            raise TaskError(f"{where}: plan_length 0 but the goal does not hold at the start: missing "
                            f"{format_state(goal - init)}")
        if length > 0 and at_start:
            raise TaskError(f"{where}: plan_length {length} but the goal already holds at the start "
                            "(an optimal plan has 0 steps)")
    spec = TaskSpec(
        name=str(data["name"]), scene=str(data["scene"]), instruction=str(data["instruction"]),
        objects=objects, init=init, goal=goal, reference_plan=tuple(plan), plan_length=length,
        layout=layout, source=source, domain_name=domain.name,
    )
    if plan:
        prob = spec.problem(domain)
        result = check_plan(prob, spec.reference_actions(prob))
        if not result.ok:
            raise TaskError(f"{source}: reference_plan is invalid: {result.message}")
        if length is not None and length != len(plan):
            raise TaskError(f"{source}: plan_length {length} but reference_plan has {len(plan)} steps")
    if at_start:
        log.warning("%s: the goal %s already holds at the start: the plan is empty", source,
                    format_state(goal))
    return spec


def _yaml_error(path: Path, err: yaml.YAMLError) -> TaskError:
    # PyYAML's messages span several lines with a caret; keep the problem and its line.
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None)
    if mark is not None and problem:
        context = getattr(err, "context", None)
        what = f"{context}: {problem}" if context else problem
        return TaskError(f"{path}:{mark.line + 1}: malformed YAML: {what}")
    return TaskError(f"{path}: malformed YAML: {' '.join(str(err).split())}")


def load_task_file(path: str | Path, domain: Domain | None = None) -> TaskSpec:
    """Load and check a task file; any problem with it is a one-line :class:`TaskError`."""
    path = Path(path)
    if not path.is_file():
        raise TaskError(f"task file not found: {path}")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise TaskError(f"{path}: cannot read the task file: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise TaskError(f"{path}: not UTF-8 text (byte 0x{err.object[err.start]:02x} at offset "
                        f"{err.start}); save the task file as UTF-8") from None
    try:
        data = yaml.load(text, Loader=_Loader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        raise _yaml_error(path, err) from None
    return parse_task(data, str(path), domain)


def _suite_root() -> Path:
    return Path(str(resources.files("hwm.tasks") / SUITE_DIR))


def list_tasks(suite: str | None = None) -> list[str]:
    """Names of built-in tasks (``loho/t1`` ...), optionally of one suite (``loho``, ``short``)."""
    root = _suite_root()
    names = sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))
    return [n for n in names if suite is None or n.startswith(suite + "/")]


def list_suites() -> list[str]:
    """The built-in suites: ``loho`` (the five LoHo tasks), ``loho-long`` (longer goals in the same scenes, never
    trained on), ``short`` (the short training tasks)."""
    return sorted(p.name for p in _suite_root().iterdir() if p.is_dir())


BENCHMARK_SUITES = ("loho", "loho-long")
"""Suites whose goals training never sees: the LoHo benchmark and its longer held-out goals."""


def benchmark_goals() -> set[frozenset[Atom]]:
    """The goals of the benchmark suites (:data:`BENCHMARK_SUITES`): the trace generator and the random scene goals
    leave them out."""
    return {load_task(n).goal for suite in BENCHMARK_SUITES for n in list_tasks(suite)}


def expand_tasks(text: str) -> list[str]:
    """Task names from comma-separated suite names, task names or task files (``loho``, ``loho/t1,short``),
    in order (a task named twice counts twice), each loaded so that a typo fails here, before any work starts."""
    parts = [t.strip() for t in text.split(",") if t.strip()]
    if not parts:
        raise TaskError(f"no task given in {text!r}: name a suite ({', '.join(list_suites())}) or tasks")
    suites = set(list_suites())
    out: list[str] = []
    for part in parts:
        names = list_tasks(part) if part in suites else [part]
        for name in names:
            load_task(name)
        out += names
    return out


def load_task(name_or_path: str, domain: Domain | None = None) -> TaskSpec:
    """Load a built-in task by name (``loho/t1``) or any task file by path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.is_file():
        return load_task_file(path, domain)
    candidate = _suite_root() / f"{name_or_path}.yaml"
    if not candidate.is_file():
        known = list_tasks()
        close = [n for n in known if name_or_path.split("/")[-1] in n][:5]
        hint = f" Did you mean: {', '.join(close)}?" if close else ""
        raise TaskError(f"unknown task {name_or_path!r}.{hint} Run `hwm tasks` to list them.")
    return load_task_file(candidate, domain)
