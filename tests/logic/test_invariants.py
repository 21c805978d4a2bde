"""The mutually exclusive atoms of the tabletop domain, and the plan validator applying them."""

from collections import deque
from pathlib import Path

import pytest

from hwm.errors import DomainError, PlanError
from hwm.logic import Atom, Problem, builtin_domain, check_plan, load_domain, load_problem, parse_plan, validate_plan
from hwm.logic.invariants import TABLETOP, conflicts, first_conflict, mutex_groups, unpreserved
from hwm.tasks import load_task

DOMAIN_FILE = Path(__file__).resolve().parents[2] / "hwm" / "logic" / "assets" / "tabletop.pddl"


@pytest.mark.parametrize("name", ["tabletop", "libero"])
def test_the_shipped_domains_keep_every_group(name):
    domain = builtin_domain(name)
    assert mutex_groups(domain) == TABLETOP
    assert unpreserved(domain) == []


def test_every_reachable_state_of_a_task_is_free_of_conflicts():
    # Exhaustive search from loho/t1 (4 objects, 2 surfaces, a drawer): a few hundred states.
    problem = load_task("loho/t1").problem()
    seen, todo = {problem.init}, deque([problem.init])
    while todo:
        state = todo.popleft()
        assert conflicts(state, TABLETOP) == [], state
        for action in problem.applicable(state):
            nxt = action.apply(state)
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    assert len(seen) > 100


@pytest.mark.parametrize(
    "atoms, group, expected",
    [
        (["(handempty)", "(grasped a)"], "hand", ["(grasped a)", "(handempty)"]),
        (["(grasped a)", "(grasped b)"], "hand", ["(grasped a)", "(grasped b)"]),
        (["(on a t)", "(in a c)"], "place", ["(in a c)", "(on a t)"]),
        (["(open d)", "(closed d)"], "drawer", ["(closed d)", "(open d)"]),
    ],
)
def test_conflicts_name_the_group_and_atoms(atoms, group, expected):
    parsed = {Atom(t[1:-1].split()[0], tuple(t[1:-1].split()[1:])) for t in atoms}
    conflict = first_conflict(parsed, builtin_domain())
    assert conflict is not None and conflict.group.name == group
    assert [str(a) for a in conflict.atoms] == expected
    assert " and ".join(expected) in str(conflict)


def test_distinct_instances_do_not_conflict():
    state = {Atom("on", ("a", "t")), Atom("on", ("b", "t")), Atom("open", ("d",)), Atom("closed", ("e",)),
             Atom("grasped", ("c",))}
    assert conflicts(state, TABLETOP) == []


def test_check_plan_refuses_a_contradictory_initial_state():
    # The reproduction of the double grasp: (handempty) next to (grasped butter_1) lets pick apply.
    spec = load_task("loho/t1")
    problem = spec.problem()
    init = problem.init | {Atom("grasped", ("butter_2",))}
    plan = parse_plan("(pick butter_1 table)", problem)
    result = check_plan(problem, plan, init=init)
    assert not result.valid and result.failed_step is None
    assert result.message.startswith("initial state: (grasped butter_2) and (handempty) cannot both hold")
    assert result.conflict == (Atom("grasped", ("butter_2",)), Atom("handempty"))
    with pytest.raises(PlanError, match=r"\(grasped butter_2\) and \(handempty\)"):
        validate_plan(problem, plan, init=init)


def _loose_domain(tmp_path):
    # A domain whose pick forgets to require (handempty): two objects can end up held at once.
    text = DOMAIN_FILE.read_text()
    strict = ":precondition (and (handempty) (on ?o ?s))"
    assert strict in text
    path = tmp_path / "loose.pddl"
    path.write_text(text.replace(strict, ":precondition (on ?o ?s)"))
    return load_domain(path)


def test_unpreserved_finds_an_action_that_breaks_a_group(tmp_path):
    assert unpreserved(_loose_domain(tmp_path)) == [
        "hand: pick adds (grasped ?o) without deleting another hand atom it requires"
    ]


def test_check_plan_names_the_first_step_that_holds_two_objects(tmp_path):
    domain = _loose_domain(tmp_path)
    objects = {"a": "movable", "b": "movable", "table": "surface"}
    init = frozenset({Atom("handempty"), Atom("on", ("a", "table")), Atom("on", ("b", "table"))})
    problem = Problem(domain, objects, init, frozenset({Atom("grasped", ("b",))}))
    result = check_plan(problem, parse_plan("(pick a table) (pick b table)", problem))
    assert not result.valid and result.failed_step == 1 and len(result.states) == 2
    assert result.message == ("step 2 (pick b table): leads to a contradictory state: (grasped a) and "
                              "(grasped b) cannot both hold: the gripper is empty or holds one object")


def test_a_pddl_problem_with_contradictory_init_is_refused(tmp_path):
    path = tmp_path / "p.pddl"
    path.write_text("(define (problem p) (:domain tabletop) (:objects b - movable t - surface)\n"
                    " (:init (on b t) (grasped b)) (:goal (and (on b t))))\n")
    with pytest.raises(DomainError, match=r"p.pddl: init: \(grasped b\) and \(on b t\) cannot both hold"):
        load_problem(path, builtin_domain())
