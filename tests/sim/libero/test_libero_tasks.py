"""The LIBERO tasks are ordinary task files: they load, every planner plans them, and their LIBERO problems
(BDDL) say the same goal through the bindings. Runs without the LIBERO extra (LIBERO-10's BDDL files are copies
of the package's; tests/sim/libero/test_libero_env.py compares them when the extra is installed)."""

import re

import pytest

from hwm.errors import TaskError
from hwm.logic.core import Atom
from hwm.logic.planner import HEURISTICS, METHODS, plan
from hwm.logic.validate import check_plan
from hwm.sim.libero.suite import list_libero_tasks, load_libero_task

LOHO = [f"libero-loho/t{i}" for i in range(1, 6)]
LIBERO_10 = [f"libero-10/t{i}" for i in range(1, 11)]
LENGTHS = {"libero-loho/t1": 5, "libero-loho/t2": 6, "libero-loho/t3": 6, "libero-loho/t4": 6, "libero-loho/t5": 7,
           **dict(zip(LIBERO_10, (4, 4, 3, 3, 4, 2, 4, 4, 4, 3), strict=True))}
ALL = LOHO + LIBERO_10
OPTIMAL = {("bfs", "lmcut"), ("astar", "lmcut"), ("astar", "hmax")}


def test_the_suites_are_listed():
    assert list_libero_tasks("libero-loho") == LOHO
    assert list_libero_tasks("libero-10") == LIBERO_10
    assert list_libero_tasks() == LIBERO_10 + LOHO


@pytest.mark.parametrize("name", ALL)
def test_a_task_loads_with_its_reference_plan(name):
    task = load_libero_task(name)
    spec = task.spec
    assert spec.plan_length == LENGTHS[name] == len(spec.reference_plan)
    assert check_plan(spec.problem(), spec.reference_actions()).ok
    assert task.bddl.is_file() and task.table in ("kitchen_table", "living_room_table", "study_table")
    # LIBERO ships init states for its own suites only.
    assert (task.init_states is not None) == name.startswith("libero-10/")


def test_the_stove_tasks_use_the_libero_domain():
    for name in LIBERO_10:
        spec = load_libero_task(name).spec
        uses_stove = "stove" in spec.objects.values()
        assert spec.domain_name == ("libero" if uses_stove else "tabletop"), name
    # The stove has to be turned on first: the optimal plan of t3 has the turn-on in it.
    problem = load_libero_task("libero-10/t3").spec.problem()
    assert any(a.name == "turn-on" for a in plan(problem, method="astar", heuristic="lmcut").actions)


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize(("method", "heuristic"), [(m, h) for m in METHODS for h in HEURISTICS
                                                   if m != "bfs" or h == "lmcut"])
def test_every_planner_plans_a_loho_task(name, method, heuristic):
    spec = load_libero_task(name).spec
    problem = spec.problem()
    result = plan(problem, method=method, heuristic=heuristic)
    assert check_plan(problem, list(result.actions)).ok
    if (method, heuristic) in OPTIMAL:
        assert len(result.actions) == LENGTHS[name]


def _bddl_goal(text: str) -> list[tuple[str, ...]]:
    goal = text[text.index("(:goal"):]
    return [tuple(m.split()) for m in re.findall(r"\((?:In|On|Open|Close|Turnon) [^()]+\)", goal)
            for m in [m.strip("()")]]


@pytest.mark.parametrize("name", ALL)
def test_the_bddl_goal_is_the_task_goal_through_the_bindings(name):
    task = load_libero_task(name)
    text = task.bddl.read_text()
    ours = {lib: (r, pred) for r, pred, lib in task.regions}
    drawers = {lib: d for d, lib in task.drawers}
    switches = {lib: s for s, lib in task.switches}
    domain = task.spec.problem().domain
    mapped = set()
    for words in _bddl_goal(text):
        if words[0] == "Close":
            mapped.add(Atom("closed", (drawers[words[1]],)))
        elif words[0] == "Open":
            mapped.add(Atom("open", (drawers[words[1]],)))
        elif words[0] == "Turnon":
            mapped.add(Atom("turned-on", (switches[words[1]],)))
        else:
            region, pred = ours[words[2]]
            assert pred == words[0].lower()
            surface = domain.is_subtype(task.spec.objects[region], "surface")
            mapped.add(Atom("on" if surface else "in", (words[1], region)))
    assert mapped == set(task.spec.goal)
    language = re.search(r"\(:language ([^)]*)\)", text).group(1)
    assert language == task.spec.instruction


@pytest.mark.parametrize("name", ALL)
def test_every_movable_is_a_bddl_object(name):
    task = load_libero_task(name)
    declared = re.search(r"\(:objects(.*?)\)", task.bddl.read_text(), re.S).group(1)
    names = {w for line in declared.splitlines() for w in line.split("-")[0].split()}
    assert set(task.spec.movables) <= names


def test_an_unknown_libero_task_names_the_known_ones():
    with pytest.raises(TaskError, match="libero-loho/t1"):
        load_libero_task("libero-loho/t9")
