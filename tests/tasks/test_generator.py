from hwm.logic import check_plan
from hwm.tasks import random_problem


def test_random_problems_are_solvable_deterministic_and_in_range():
    lengths = []
    for seed in range(9_000_000, 9_000_012):
        g = random_problem(seed, 1, 20)
        assert check_plan(g.spec.problem(), g.solution.actions).ok
        assert 1 <= len(g.solution) <= 20 and g.spec.plan_length == len(g.solution)
        lengths.append(len(g.solution))
        again = random_problem(seed, 1, 20)
        assert again.spec.init == g.spec.init and again.spec.goal == g.spec.goal
        assert again.solution.actions == g.solution.actions
    assert len(set(lengths)) >= 5  # lengths are spread, not one size


def test_long_problems_reach_twenty_steps():
    g = random_problem(9_000_100, 18, 20)
    assert 18 <= len(g.solution) <= 20
    assert g.spec.instruction.startswith("put") or "close" in g.spec.instruction
