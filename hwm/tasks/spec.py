"""Task files: YAML data describing a symbolic problem plus what the simulator needs.

A task file has: ``name``, ``scene`` (a simulator scene), ``instruction`` (natural language),
``objects`` (type -> names), ``init`` and ``goal`` (canonical atoms), an optional
``reference_plan`` (canonical actions; the order the Q-Score follows), ``plan_length`` and an optional
``layout`` (object -> table region hint, e.g. ``front``). Errors name the file and line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from hwm.errors import HwmError, TaskError
from hwm.logic.codec import parse_action_ref, parse_atom
from hwm.logic.core import Atom, Domain, GroundAction, Problem
from hwm.logic.pddl_io import builtin_domain
from hwm.logic.validate import check_atoms, check_plan

SUITE_DIR = "suite"
REQUIRED = ("name", "scene", "instruction", "objects", "init", "goal")
OPTIONAL = ("reference_plan", "plan_length", "layout", "description")
LAYOUT_REGIONS = ("front", "back", "left", "right", "center")


class _Str(str):
    """A string that remembers the YAML line it came from."""

    line: int = 0


class _Loader(yaml.SafeLoader):
    pass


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


def _where(source: str, value: object) -> str:
    line = getattr(value, "line", 0)
    return f"{source}:{line}" if line else source


def parse_task(data: Any, source: str = "<task>", domain: Domain | None = None) -> TaskSpec:
    """Build and check a :class:`TaskSpec` from parsed YAML (errors name ``source`` and line)."""
    domain = domain or builtin_domain()
    if not isinstance(data, dict):
        raise TaskError(f"{source}: a task file must be a mapping with keys {', '.join(REQUIRED)}")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise TaskError(f"{source}: missing key(s) {', '.join(missing)}")
    unknown = sorted(set(data) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise TaskError(f"{_where(source, unknown[0])}: unknown key {unknown[0]!r}")
    objects: dict[str, str] = {}
    if not isinstance(data["objects"], dict):
        raise TaskError(f"{source}: 'objects' must map a type to a list of names")
    for typ, names in data["objects"].items():
        if typ not in domain.types:
            raise TaskError(
                f"{_where(source, typ)}: unknown type {typ!r}; the domain has {sorted(domain.types)}"
            )
        for obj in names or []:
            if obj in objects:
                raise TaskError(f"{_where(source, obj)}: object {obj!r} declared twice")
            objects[str(obj)] = str(typ)
    problem = Problem(domain, objects, frozenset(), frozenset(), name=str(data["name"]))

    def atoms(key: str) -> frozenset[Atom]:
        items = data[key] or []
        if not isinstance(items, list):
            raise TaskError(f"{source}: {key!r} must be a list of atoms like (on butter_1 table)")
        out: set[Atom] = set()
        for text in items:
            try:
                atom = parse_atom(str(text))
                check_atoms(problem, [atom], key)
            except HwmError as err:
                raise TaskError(f"{_where(source, text)}: {err}") from None
            out.add(atom)
        return frozenset(out)

    init, goal = atoms("init"), atoms("goal")
    plan: list[tuple[str, tuple[str, ...]]] = []
    for text in data.get("reference_plan") or []:
        try:
            ref = parse_action_ref(str(text))
            problem.action(*ref)
        except HwmError as err:
            raise TaskError(f"{_where(source, text)}: reference_plan: {err}") from None
        plan.append(ref)
    layout = {str(k): str(v) for k, v in (data.get("layout") or {}).items()}
    for obj, region in layout.items():
        if obj not in objects:
            raise TaskError(f"{_where(source, obj)}: layout names unknown object {obj!r}")
        if region not in LAYOUT_REGIONS:
            raise TaskError(f"{_where(source, region)}: layout region must be one of {LAYOUT_REGIONS}")
    length = data.get("plan_length")
    if length is not None and (not isinstance(length, int) or length < 1):
        raise TaskError(f"{source}: plan_length must be a positive integer")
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
    return spec


def load_task_file(path: str | Path, domain: Domain | None = None) -> TaskSpec:
    path = Path(path)
    if not path.is_file():
        raise TaskError(f"task file not found: {path}")
    try:
        data = yaml.load(path.read_text(), Loader=_Loader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        raise TaskError(f"{path}: malformed YAML: {err}") from None
    return parse_task(data, str(path), domain)


def _suite_root() -> Path:
    return Path(str(resources.files("hwm.tasks") / SUITE_DIR))


def list_tasks(suite: str | None = None) -> list[str]:
    """Names of built-in tasks (``loho/t1`` ...), optionally of one suite (``loho``, ``short``)."""
    root = _suite_root()
    names = sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))
    return [n for n in names if suite is None or n.startswith(suite + "/")]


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
