import dataclasses

import numpy as np
import pytest

from hwm.errors import HwmError, PlanningFailed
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


@pytest.mark.parametrize(("args", "says"), [
    ({"seed": -1}, "seed must be >= 0, got -1"),
    ({"seed": "3"}, "seed takes a whole number, got '3'"),
    ({"seed": True}, "seed takes a whole number"),
    ({"min_steps": 0}, "min_steps must be >= 1, got 0"),
    ({"min_steps": 1.0}, "min_steps takes a whole number, got 1.0"),
    ({"min_steps": 5, "max_steps": 2}, "min_steps must be <= max_steps, got 5 > 2"),
    ({"max_steps": 21}, "max_steps must be <= 20, got 21"),
    ({"max_tries": 0}, "max_tries must be >= 1"),
    ({"optimal_budget": -1}, "optimal_budget must be >= 0"),
])
def test_bad_arguments_are_an_hwm_error_naming_the_argument(args, says):
    with pytest.raises(HwmError, match=f"random_problem: {says}"):
        random_problem(**{"seed": 9_000_000, **args})


def test_no_problem_of_a_fitting_length_is_planning_failed(monkeypatch):
    from hwm.tasks import generator

    real = generator._sample
    # every sample's goal already holds: none is kept, however many tries
    monkeypatch.setattr(generator, "_sample", lambda rng, target, name: dataclasses.replace(
        real(rng, target, name), goal=frozenset()))
    with pytest.raises(PlanningFailed, match=r"random_problem\(seed=9000000\): no problem .* after 3 tries"):
        random_problem(9_000_000, 2, 4, max_tries=3)


def test_numpy_integers_are_whole_numbers():
    g = random_problem(np.int64(9_000_001), np.int64(2), 4)
    assert g.seed == 9_000_001 and type(g.seed) is int and 2 <= len(g.solution) <= 4
