"""Random problems in the tabletop domain with plans of 1 to 20 steps (RoboCerebra-like lengths).

Used to train and test the logical world model beyond the fixed suites. Deterministic from a seed.
Each problem's plan length is the optimal one (A* with LM-cut), so it can serve as the reference.
"""

from __future__ import annotations

import contextlib
import dataclasses
import numbers
import random
from dataclasses import dataclass

from hwm.errors import HwmError, PlanningFailed
from hwm.logic.core import Atom
from hwm.logic.planner import PlanResult, plan
from hwm.tasks.spec import TaskSpec

MOVABLE_CLASSES = (
    "butter", "chocolate_pudding", "alphabet_soup", "tomato_sauce", "cream_cheese",
    "salad_dressing", "black_bowl", "ketchup", "milk", "orange_juice", "bbq_sauce", "white_mug",
)
SURFACE_CLASSES = ("wooden_tray", "plate", "cabinet_top")
CONTAINER_CLASSES = ("basket",)
DRAWER_CLASSES = ("drawer",)
MAX_STEPS = 20  # the longest plans the generator is built for (docs/logic.md; `hwm random --max-steps`)


@dataclass(frozen=True)
class GeneratedProblem:
    spec: TaskSpec
    solution: PlanResult
    seed: int


def _names(rng: random.Random, classes: tuple[str, ...], n: int) -> list[str]:
    counts: dict[str, int] = {}
    out = []
    for _ in range(n):
        c = rng.choice(classes)
        counts[c] = counts.get(c, 0) + 1
        out.append(f"{c}_{counts[c]}")
    return out


def _phrase(name: str) -> str:
    base, _, idx = name.rpartition("_")
    return f"the {base.replace('_', ' ')} {idx}" if idx != "1" else f"the {base.replace('_', ' ')}"


def instruction_for(goal: frozenset[Atom]) -> str:
    """A plain English instruction listing the goal atoms (no plan, no order)."""
    parts = []
    for a in sorted(goal):
        if a.predicate == "on":
            parts.append(f"put {_phrase(a.args[0])} on {_phrase(a.args[1])}")
        elif a.predicate == "in":
            parts.append(f"put {_phrase(a.args[0])} in {_phrase(a.args[1])}")
        elif a.predicate == "closed":
            parts.append(f"close {_phrase(a.args[0])}")
        elif a.predicate == "open":
            parts.append(f"open {_phrase(a.args[0])}")
        elif a.predicate == "grasped":
            parts.append(f"hold {_phrase(a.args[0])}")
        elif a.predicate == "handempty":
            parts.append("leave the gripper empty")
    return ", ".join(parts[:-1]) + (" and " if len(parts) > 1 else "") + parts[-1]


def _sample(rng: random.Random, target: int, name: str) -> TaskSpec:
    # Each moved object costs a pick and a place; drawer operations add one step each. Drawers start
    # open or closed and goals may ask for either independently of the target's parity, so that every
    # action (close-drawer included) and every drawer situation appears in the data; the caller keeps
    # the sample whose optimal length comes closest to ``target``.
    n_move = max(1, target // 2) if target > 1 else rng.randint(0, 1)
    n_movable = min(12, n_move + rng.randint(0, 3))
    movables = _names(rng, MOVABLE_CLASSES, n_movable)
    surfaces = ["table", *_names(rng, SURFACE_CLASSES, rng.randint(0, 2))]
    containers = _names(rng, CONTAINER_CLASSES, rng.randint(0, 2))
    drawers = _names(rng, DRAWER_CLASSES, 1 if n_move == 0 else rng.choice((0, 1, 1, 2)))
    if len(surfaces) + len(containers) + len(drawers) < 2:
        containers = ["basket_1"]
    regions = [("on", s) for s in surfaces] + [("in", c) for c in containers + drawers]
    init: set[Atom] = {Atom("handempty")}
    drawer_open = {d: rng.random() < 0.5 for d in drawers}
    for d in drawers:
        init.add(Atom("open" if drawer_open[d] else "closed", (d,)))
    where: dict[str, tuple[str, str]] = {}
    for m in movables:
        where[m] = rng.choice(regions)
        init.add(Atom(where[m][0], (m, where[m][1])))
    goal: set[Atom] = set()
    for m in rng.sample(movables, min(n_move, len(movables))):
        options = [r for r in regions if r != where[m]]
        into_drawer = [r for r in options if r[1] in drawers]
        # Drawers are a small share of the regions; favour them so drawer plans are common.
        pred, region = rng.choice(into_drawer if into_drawer and rng.random() < 0.3 else options)
        goal.add(Atom(pred, (m, region)))
    for d in drawers:
        # Drawers that take part in the goal are often to be left closed (LoHo-like), others sometimes.
        used = any(a.args[-1] == d for a in goal)
        if rng.random() < (0.6 if used else 0.3) or (n_move == 0 and not goal):
            goal.add(Atom("closed" if rng.random() < 0.7 else "open", (d,)))
    objects = {m: "movable" for m in movables}
    objects.update({s: "surface" for s in surfaces})
    objects.update({c: "container" for c in containers})
    objects.update({d: "drawer" for d in drawers})
    return TaskSpec(
        name=name, scene="random", instruction=instruction_for(frozenset(goal)), objects=objects,
        init=frozenset(init), goal=frozenset(goal), source="<generator>",
    )


def _check_arguments(**values: int) -> None:
    """Refuse an argument of random_problem that is no whole number or lies outside its range."""
    lowest = {"seed": 0, "min_steps": 1, "max_steps": 1, "max_tries": 1, "optimal_budget": 0}
    for name, value in values.items():
        if not isinstance(value, numbers.Integral) or isinstance(value, bool):
            raise HwmError(f"random_problem: {name} takes a whole number, got {value!r}")
        if value < lowest[name]:
            raise HwmError(f"random_problem: {name} must be >= {lowest[name]}, got {value}")
    if values["max_steps"] > MAX_STEPS:
        raise HwmError(f"random_problem: max_steps must be <= {MAX_STEPS}, got {values['max_steps']}")
    if values["min_steps"] > values["max_steps"]:
        raise HwmError(f"random_problem: min_steps must be <= max_steps, got {values['min_steps']} > "
                       f"{values['max_steps']}")


def random_problem(
    seed: int, min_steps: int = 1, max_steps: int = 20, max_tries: int = 12,
    optimal_budget: int = 3000,
) -> GeneratedProblem:
    """A random problem whose plan has ``min_steps``..``max_steps`` steps.

    A target length is drawn uniformly first, so lengths spread across the range. The plan comes
    from GBFS (fast); A* with LM-cut then tries, within ``optimal_budget`` expansions, to find a
    shorter one or prove it optimal (``solution.optimal`` says which).

    A bad argument is an HwmError naming it; no problem of a fitting length within ``max_tries`` samples is
    PlanningFailed.
    """
    _check_arguments(seed=seed, min_steps=min_steps, max_steps=max_steps, max_tries=max_tries,
                     optimal_budget=optimal_budget)
    # numpy integers pass the check; random.Random takes only Python ints
    seed, min_steps, max_steps = int(seed), int(min_steps), int(max_steps)
    max_tries, optimal_budget = int(max_tries), int(optimal_budget)
    rng = random.Random(seed)
    target = rng.randint(min_steps, max_steps)
    best: tuple[int, TaskSpec, PlanResult] | None = None
    for _ in range(max_tries):
        spec = _sample(rng, target, f"random/{seed}")
        if not spec.goal or spec.goal <= spec.init:
            continue
        result = plan(spec.problem(), method="gbfs", heuristic="hadd", timeout_s=30)
        with contextlib.suppress(PlanningFailed):
            result = plan(spec.problem(), method="astar", heuristic="lmcut",
                          max_expansions=optimal_budget)
        if not min_steps <= len(result) <= max_steps:
            continue
        gap = abs(len(result) - target)
        if best is None or gap < best[0]:
            best = (gap, spec, result)
        if gap == 0:
            break
    if best is None:
        raise PlanningFailed(f"random_problem(seed={seed}): no problem with a plan of {min_steps}-{max_steps} steps "
                             f"after {max_tries} tries; allow more tries (max_tries) or a wider range of steps")
    _, spec, result = best
    ref = tuple((a.name, a.args) for a in result.actions)
    spec = dataclasses.replace(spec, reference_plan=ref, plan_length=len(ref))
    return GeneratedProblem(spec, result, seed)
