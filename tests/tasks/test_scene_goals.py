"""Random goals in a task's scene (hwm.tasks.scene_goals): new goals on the task's own objects, start and layout,
optimal plans of the asked length, and never a goal the benchmark scores or a plan through a held-out end state."""

import random

import pytest

from hwm.errors import HwmError
from hwm.logic.core import apply
from hwm.logic.planner import plan
from hwm.tasks import expand_tasks, load_task
from hwm.tasks.scene_goals import held_out, random_scene_goal

SEEDS = range(8)


@pytest.mark.parametrize("name", expand_tasks("loho"))
def test_random_goals_are_new_reachable_and_keep_the_scene(name):
    spec = load_task(name)
    goals, ends = held_out()
    drawn = set()
    for seed in SEEDS:
        g = random_scene_goal(spec, random.Random(seed), steps=(2, 10))
        assert (g.name, g.scene, g.objects, g.init, g.layout) == (spec.name, spec.scene, spec.objects, spec.init,
                                                                  spec.layout)
        assert g.goal not in goals and not g.goal <= g.init
        problem = g.problem()
        state = problem.init
        for action in g.reference_actions(problem):
            assert action.applicable(state)
            state = apply(state, action)
            assert state not in ends  # the held-out suite's end states stay unseen
        assert g.goal <= state and 2 <= g.plan_length <= 10
        assert len(plan(problem)) == g.plan_length  # a shortest plan
        assert g.instruction and g.instruction != spec.instruction
        drawn.add(g.goal)
    assert len(drawn) >= len(SEEDS) // 2  # the draws vary
    again = random_scene_goal(spec, random.Random(SEEDS[-1]), steps=(2, 10))
    assert again.goal == g.goal and again.reference_plan == g.reference_plan  # deterministic from the stream


def test_the_held_out_end_states_are_those_of_loho_long():
    goals, ends = held_out()
    assert len(ends) == len(expand_tasks("loho-long")) and all(load_task(n).goal in goals
                                                                for n in expand_tasks("loho,loho-long"))


def test_a_bad_step_range_is_refused():
    with pytest.raises(HwmError, match="1 <= min <= max"):
        random_scene_goal(load_task("loho/t1"), random.Random(0), steps=(5, 2))
