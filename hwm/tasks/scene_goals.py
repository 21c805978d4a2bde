"""Random goals in a task's own scene: demonstrations that cover a scene's symbolic states beyond its one goal.

A LoHo task shows one goal and its plans; a model trained on those sees only the states along them, and a new goal
in the same scene (the ``loho-long`` suite) leads through states it never saw. :func:`random_scene_goal` draws
another goal from the same objects, start state and layout: some of the objects, each to another region of the
scene, and the drawers' final state, with a random shortest plan to it. Goals the benchmark scores
(``hwm.tasks.benchmark_goals``) are never drawn, and neither is a plan that passes through the end state
of a held-out suite's plan (``loho-long``), so that suite stays new.
"""

from __future__ import annotations

import dataclasses
import random
from functools import cache

from hwm.errors import HwmError
from hwm.logic.core import Atom, Problem
from hwm.tasks.generator import instruction_for
from hwm.tasks.spec import TaskSpec

GOAL_STEPS = (2, 10)  # the range of the drawn goals' shortest plans (LoHo's are 5-7, loho-long's 7-10)
HELD_OUT_SUITES = ("loho-long",)  # suites whose plans' end states training data never passes through
PLACEMENTS = ("on", "in")
# Objects per region that the scripted expert still manages (three in the drawer and it cannot close it), and the
# objects too wide for a drawer or the basket.
CAPACITY = {"drawer": 2, "container": 4, "surface": 5}
BIG = ("black_bowl",)
TRIES = 200


@cache
def held_out() -> tuple[frozenset[frozenset[Atom]], frozenset[frozenset[Atom]]]:
    """(the benchmark's goals, the end states of the held-out suites' reference plans)."""
    from hwm.logic.core import apply
    from hwm.tasks import benchmark_goals, list_tasks, load_task

    ends = set()
    for suite in HELD_OUT_SUITES:
        for name in list_tasks(suite):
            spec = load_task(name)
            problem = spec.problem()
            state = problem.init
            for action in spec.plan_actions(problem):
                state = apply(state, action)
            ends.add(state)
    return frozenset(benchmark_goals()), frozenset(ends)


def _sample_goal(problem: Problem, rng: random.Random) -> frozenset[Atom]:
    """Some of the scene's objects, each to a random place other than its own (within what the scene's
    regions hold, as far as the scripted expert manages), and each drawer's final state."""
    movables = problem.objects_of("movable")
    start = {a.args[0]: a.args[1] for a in problem.init if a.predicate in PLACEMENTS}
    regions = problem.objects_of("surface") + problem.objects_of("container") + problem.objects_of("drawer")
    load = {r: sum(1 for o in movables if start.get(o) == r) for r in regions}
    goal: set[Atom] = set()
    for obj in rng.sample(movables, rng.randint(1, len(movables))):
        options = [r for r in regions if r != start.get(obj) and load[r] < _capacity(problem, r)
                   and not (_kind(problem, r) != "surface" and obj.startswith(BIG))]
        if not options:
            continue
        region = rng.choice(options)
        load[region] += 1
        if start.get(obj) in load:
            load[start[obj]] -= 1
        goal.add(Atom("on" if _kind(problem, region) == "surface" else "in", (obj, region)))
    if not goal:
        return frozenset()
    for drawer in problem.objects_of("drawer"):
        goal.add(Atom("closed" if rng.random() < 0.7 else "open", (drawer,)))
    return frozenset(goal)


def _kind(problem: Problem, region: str) -> str:
    for kind in ("drawer", "container", "surface"):
        if problem.domain.is_subtype(problem.objects[region], kind):
            return kind
    raise HwmError(f"{problem.name}: {region} is not a surface, container or drawer")


def _capacity(problem: Problem, region: str) -> int:
    return 10**6 if region == "table" else CAPACITY[_kind(problem, region)]


def random_scene_goal(spec: TaskSpec, rng: random.Random, steps: tuple[int, int] = GOAL_STEPS) -> TaskSpec:
    """``spec`` with a random goal, its instruction and a random shortest plan (``reference_plan``) of
    ``steps[0]``-``steps[1]`` actions; the name, scene, objects, start state and layout stay the task's."""
    from hwm.errors import PlanningFailed
    from hwm.logic.planner import random_optimal_plan

    lo, hi = steps
    if not 1 <= lo <= hi:
        raise HwmError(f"goal steps must satisfy 1 <= min <= max, got {steps}")
    goals, ends = held_out()
    base = spec.problem()
    for _ in range(TRIES):
        goal = _sample_goal(base, rng)
        if not goal or goal in goals:  # (every goal moves an object: never true at the start)
            continue
        problem = Problem(base.domain, dict(base.objects), base.init, goal, name=spec.name)
        try:
            plan = random_optimal_plan(problem, rng)
        except PlanningFailed:
            continue
        if not lo <= len(plan) <= hi:
            continue
        state, passes = base.init, False
        for action in plan:
            state = action.apply(state)
            passes = passes or state in ends
        if passes:
            continue
        return dataclasses.replace(spec, goal=goal, instruction=instruction_for(goal),
                                   reference_plan=tuple((a.name, a.args) for a in plan), plan_length=len(plan))
    raise HwmError(f"{spec.name}: no random goal of {lo}-{hi} steps found in {TRIES} tries")
