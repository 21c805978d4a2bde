"""Symbolic layer: parsing, transitions and planning speed."""

from __future__ import annotations

import statistics
import time

from hwm.logic import builtin_domain, load_domain, plan
from hwm.logic.planner import _Task
from hwm.tasks import list_tasks, load_task, random_problem


def _median_ms(fn, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1000


def rows(quick: bool = False) -> list[dict]:
    n = 3 if quick else 15
    out = []
    path = builtin_domain().source
    out.append({"name": "parse domain (pddl library)", "value": _median_ms(lambda: load_domain(path), n),
                "unit": "ms", "note": "median"})
    out.append({"name": "load + check a task file", "value": _median_ms(lambda: load_task("loho/t5"), n),
                "unit": "ms", "note": "loho/t5, includes reference-plan check"})
    # Transitions: successor generation on the states of a long random problem.
    g = random_problem(2_000_000, 20, 20)
    problem = g.spec.problem()
    task = _Task(problem, problem.ground_actions())
    states = [task.encode(s) for s in g.solution.states]
    t0, count = time.perf_counter(), 0
    reps = 20 if quick else 200
    for _ in range(reps):
        for s in states:
            for _ in task.successors(s):
                count += 1
    out.append({"name": "transitions (successor generation)", "value": count / (time.perf_counter() - t0),
                "unit": "/s", "note": f"{len(problem.objects)} objects, {len(task.actions)} ground actions"})
    out.append({"name": "LM-cut evaluations", "value": 1000 / _median_ms(lambda: task.lmcut(states[0]), n),
                "unit": "/s", "note": "20-step random problem"})
    for name in list_tasks("loho"):
        p = load_task(name).problem()
        ms = _median_ms(lambda p=p: plan(p), n)
        out.append({"name": f"plan {name} (A* + LM-cut)", "value": ms, "unit": "ms",
                    "note": f"optimal, {len(plan(p))} steps"})
    for method, heur in (("astar", "lmcut"), ("gbfs", "hadd")):
        r = plan(problem, method=method, heuristic=heur)
        ms = _median_ms(lambda m=method, h=heur: plan(problem, method=m, heuristic=h), max(1, n // 3))
        out.append({"name": f"plan 20-step random ({method} + {heur})", "value": ms, "unit": "ms",
                    "note": f"{len(r)} steps, {r.expansions} expansions"})
    return out
