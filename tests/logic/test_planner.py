import pytest

from hwm.errors import PlanningFailed
from hwm.logic import check_plan, parse_state, plan
from hwm.logic.core import Atom, Problem
from hwm.logic.planner import _Task
from hwm.tasks import list_tasks, load_task


@pytest.mark.parametrize("name", list_tasks())
def test_astar_finds_optimal_plans_for_every_builtin_task(name):
    spec = load_task(name)
    result = plan(spec.problem())
    assert result.optimal
    assert check_plan(spec.problem(), result.actions).ok
    assert len(result) == spec.plan_length


@pytest.mark.parametrize("name", ["loho/t1", "loho/t5", "short/open_drawer_put_butter"])
def test_bfs_and_astar_agree_on_length(name):
    problem = load_task(name).problem()
    assert len(plan(problem, method="bfs")) == len(plan(problem, method="astar", heuristic="hmax"))


def test_gbfs_returns_a_valid_plan():
    problem = load_task("loho/t5").problem()
    result = plan(problem, method="gbfs", heuristic="hadd")
    assert check_plan(problem, result.actions).ok and not result.optimal


def test_lmcut_is_admissible_and_tight_here():
    # Every state on an optimal plan: LM-cut must not overestimate the remaining steps.
    problem = load_task("loho/t5").problem()
    result = plan(problem, method="bfs")
    task = _Task(problem, problem.ground_actions())
    for k, state in enumerate(result.states):
        remaining = len(result) - k
        h = task.lmcut(task.encode(state))
        assert h <= remaining
        assert task.hmax(task.encode(state)) <= h


def test_closed_drawer_is_opened_first():
    spec = load_task("short/open_drawer_put_butter")
    result = plan(spec.problem())
    assert str(result.actions[0]) == "(open-drawer drawer_1)"


def test_plans_from_another_initial_state():
    problem = load_task("loho/t1").problem()
    start = parse_state(
        "(grasped butter_1) (on butter_2 table) (on chocolate_pudding_1 table) (on black_bowl_1 table) "
        "(open drawer_1)"
    )
    result = plan(problem, init=start)
    assert [a.name for a in result.actions][:1] == ["put-in"] and len(result) == 4


def test_unreachable_goal_fails_clearly():
    spec = load_task("loho/t1")
    # No action adds handempty-free "grasped" for two objects at once: unreachable goal.
    problem = Problem(spec.problem().domain, dict(spec.objects), spec.init,
                      frozenset({Atom("grasped", ("butter_1",)), Atom("grasped", ("butter_2",))}),
                      name="two-in-hand")
    with pytest.raises(PlanningFailed, match="unreachable"):
        plan(problem, method="bfs")


def test_expansion_limit_is_reported():
    problem = load_task("loho/t5").problem()
    with pytest.raises(PlanningFailed, match="expansions"):
        plan(problem, method="bfs", max_expansions=3)


def test_unknown_method():
    with pytest.raises(ValueError, match="unknown search method"):
        plan(load_task("loho/t1").problem(), method="dfs")


def test_random_optimal_plans_are_shortest_valid_and_cover_the_orders():
    import random

    from hwm.logic.planner import random_optimal_plan

    problem = load_task("loho/t5").problem()
    shortest = len(plan(problem))
    orders = set()
    for seed in range(30):
        drawn = random_optimal_plan(problem, random.Random(seed))
        assert len(drawn) == shortest and check_plan(problem, drawn).ok
        orders.add(tuple(str(a) for a in drawn))
    # The bowl can go on the cabinet first, between the drawer steps, or last: several orders, not one.
    assert len(orders) >= 4
    assert random_optimal_plan(problem, random.Random(3)) == random_optimal_plan(problem, random.Random(3))
    with pytest.raises(PlanningFailed):
        random_optimal_plan(problem, random.Random(0), init=frozenset())
