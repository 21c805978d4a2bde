"""Classical planning over the symbolic layer: breadth-first search, A* and greedy best-first.

Heuristics (domain independent, computed on the delete relaxation; negative preconditions are
dropped by the relaxation, which keeps the admissible ones admissible):

- ``lmcut``  admissible, near-perfect on the tabletop domain: A* + lmcut returns optimal plans fast
- ``hmax``   admissible, weak
- ``hadd``   inadmissible, informative: GBFS + hadd for quick near-optimal plans
- ``goalcount`` number of unmet goal atoms (inadmissible)

Internally facts are ints and states frozensets of ints; the public API speaks Atoms.
"""

from __future__ import annotations

import heapq
import itertools
import random
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from hwm.errors import PlanningFailed
from hwm.logic.core import Atom, GroundAction, Problem

INF = float("inf")
METHODS = ("bfs", "astar", "gbfs")
HEURISTICS = ("lmcut", "hmax", "hadd", "goalcount")


@dataclass(frozen=True)
class PlanResult:
    actions: tuple[GroundAction, ...]
    states: tuple[frozenset[Atom], ...]  # X_0 .. X_M
    expansions: int
    seconds: float
    optimal: bool  # guaranteed optimal by the method (BFS, or A* with an admissible heuristic)

    def __len__(self) -> int:
        return len(self.actions)


class _Task:
    """A problem compiled to integer facts, with action indices for successor generation."""

    def __init__(self, problem: Problem, actions: tuple[GroundAction, ...]):
        facts: dict[Atom, int] = {}

        def fid(a: Atom) -> int:
            return facts.setdefault(a, len(facts))

        # Negative preconditions are compiled away: every atom p that some action needs false gets
        # a complement fact "not p", kept in sync by the effects. The relaxation then still sees
        # that e.g. a closed drawer must be opened, which keeps LM-cut near-perfect here.
        negated = sorted({a for act in actions for a in act.pre_neg})
        self.complement = {a: fid(Atom("not-" + a.predicate, a.args)) for a in negated}
        comp = self.complement
        self.actions = actions
        self.pre = [
            tuple(sorted([fid(a) for a in act.pre] + [comp[a] for a in act.pre_neg]))
            for act in actions
        ]
        self.add = [
            frozenset([fid(a) for a in act.add] + [comp[a] for a in act.delete if a in comp])
            for act in actions
        ]
        self.dele = [
            frozenset([fid(a) for a in act.delete] + [comp[a] for a in act.add if a in comp])
            for act in actions
        ]
        self.goal = tuple(sorted(fid(a) for a in problem.goal))
        for a in problem.init:
            fid(a)
        self.facts = facts
        self.atoms = {i: a for a, i in facts.items()}
        self.n_facts = len(facts)
        # Successor generation: each action is triggered by one of its positive preconditions.
        self.triggered: dict[int, list[int]] = {}
        self.always: list[int] = []
        for i, pre in enumerate(self.pre):
            (self.triggered.setdefault(pre[0], []).append(i) if pre else self.always.append(i))
        # Relaxed-reachability indices.
        self.pre_of: list[list[int]] = [[] for _ in range(self.n_facts)]
        for i, pre in enumerate(self.pre):
            for f in pre:
                self.pre_of[f].append(i)
        self.achievers: list[list[int]] = [[] for _ in range(self.n_facts)]
        for i, add in enumerate(self.add):
            for f in add:
                self.achievers[f].append(i)

    def encode(self, state: frozenset[Atom]) -> frozenset[int]:
        # Atoms outside every action and the goal cannot matter to the search; drop them.
        ids = {self.facts[a] for a in state if a in self.facts}
        ids.update(c for a, c in self.complement.items() if a not in state)
        return frozenset(ids)

    def successors(self, s: frozenset[int]):
        seen: set[int] = set()
        for f in s:
            for i in self.triggered.get(f, ()):
                if i not in seen:
                    seen.add(i)
                    if all(p in s for p in self.pre[i]):
                        yield i, (s - self.dele[i]) | self.add[i]
        for i in self.always:
            yield i, (s - self.dele[i]) | self.add[i]

    # --------------------------------------------------------------- relaxed heuristics
    def _relaxed(self, s: frozenset[int], cost: list[int], combine_max: bool):
        """Bucket-queue Dijkstra over the relaxation. Returns (fact values, pcf per action)."""
        value = [INF] * self.n_facts
        unmet = [len(p) for p in self.pre]
        pcf = [-1] * len(self.pre)
        acc = [0] * len(self.pre)  # hadd: sum of precondition values
        buckets: dict[int, list[int]] = {0: list(s)}
        for f in s:
            value[f] = 0
        for i in self.always:
            for e in self.add[i]:
                c = cost[i]
                if c < value[e]:
                    value[e] = c
                    buckets.setdefault(c, []).append(e)
        done = [False] * self.n_facts
        level = 0
        while buckets:
            if level not in buckets:
                level = min(buckets)
            bucket = buckets.pop(level)
            for f in bucket:
                if done[f] or value[f] != level:
                    continue
                done[f] = True
                for i in self.pre_of[f]:
                    unmet[i] -= 1
                    acc[i] += level
                    if unmet[i] == 0:
                        pcf[i] = f  # last finalized precondition = an argmax of hmax
                        base = level if combine_max else acc[i]
                        c = base + cost[i]
                        for e in self.add[i]:
                            if c < value[e]:
                                value[e] = c
                                buckets.setdefault(c, []).append(e)
        return value, pcf

    def h_goal(self, value: list[float], combine_max: bool) -> float:
        vals = [value[g] for g in self.goal]
        if not vals:
            return 0
        return max(vals) if combine_max else sum(vals)

    def hmax(self, s: frozenset[int]) -> float:
        value, _ = self._relaxed(s, [1] * len(self.pre), True)
        return self.h_goal(value, True)

    def hadd(self, s: frozenset[int]) -> float:
        value, _ = self._relaxed(s, [1] * len(self.pre), False)
        return self.h_goal(value, False)

    def goalcount(self, s: frozenset[int]) -> float:
        return sum(1 for g in self.goal if g not in s)

    def lmcut(self, s: frozenset[int]) -> float:
        """LM-cut (Helmert & Domshlak 2009) with unit costs."""
        cost = [1] * len(self.pre)
        h = 0
        while True:
            value, pcf = self._relaxed(s, cost, True)
            goal_vals = [value[g] for g in self.goal]
            hg = max(goal_vals) if goal_vals else 0
            if hg == INF:
                return INF
            if hg == 0:
                return h
            # The artificial goal action's pcf: the goal atom of highest hmax.
            goal_pcf = self.goal[max(range(len(self.goal)), key=lambda k: goal_vals[k])]
            # Goal zone: facts with a zero-cost justification path to the goal.
            zone = {goal_pcf}
            stack = [goal_pcf]
            while stack:
                e = stack.pop()
                for i in self.achievers[e]:
                    if cost[i] == 0 and pcf[i] >= 0 and pcf[i] not in zone:
                        zone.add(pcf[i])
                        stack.append(pcf[i])
            # Before-goal zone: reachable from the state without entering the goal zone.
            by_pcf: dict[int, list[int]] = {}
            for i, p in enumerate(pcf):
                if p >= 0:
                    by_pcf.setdefault(p, []).append(i)
            before = set(s) - zone
            queue = deque(before)
            cut: set[int] = set()
            while queue:
                f = queue.popleft()
                for i in by_pcf.get(f, ()):
                    for e in self.add[i]:
                        if e in zone:
                            cut.add(i)
                        elif e not in before and value[e] < INF:
                            before.add(e)
                            queue.append(e)
            if not cut:  # cannot happen for a reachable goal; guard against an infinite loop
                return h
            m = min(cost[i] for i in cut)
            h += m
            for i in cut:
                cost[i] -= m


def _heuristic(task: _Task, name: str) -> Callable[[frozenset[int]], float]:
    if name not in HEURISTICS:
        raise ValueError(f"unknown heuristic {name!r}; choose from {HEURISTICS}")
    return getattr(task, name)


def plan(
    problem: Problem,
    method: str = "astar",
    heuristic: str = "lmcut",
    init: frozenset[Atom] | None = None,
    max_expansions: int = 500_000,
    timeout_s: float | None = 60.0,
) -> PlanResult:
    """Find a plan from ``init`` (default: the problem's initial state) to the goal.

    ``bfs`` and ``astar`` with ``lmcut``/``hmax`` return optimal (shortest) plans; ``gbfs`` is
    faster and usually near-optimal. Raises :class:`PlanningFailed` with the reason otherwise.
    """
    if method not in METHODS:
        raise ValueError(f"unknown search method {method!r}; choose from {METHODS}")
    t0 = time.perf_counter()
    task = _Task(problem, problem.ground_actions())
    start_atoms = problem.init if init is None else init
    start = task.encode(start_atoms)
    goal = task.goal
    missing = [task.atoms[g] for g in goal if not task.achievers[g] and g not in start]
    if missing:
        raise PlanningFailed(
            f"{problem.name}: goal atom {missing[0]} is false and no action achieves it"
        )
    is_goal = (lambda s: all(g in s for g in goal))
    h = (lambda s: 0.0) if method == "bfs" else _heuristic(task, heuristic)
    admissible = method == "bfs" or (method == "astar" and heuristic in ("lmcut", "hmax"))

    counter = itertools.count()
    h0 = h(start)
    if h0 == INF:
        raise PlanningFailed(f"{problem.name}: the goal is unreachable from the given state")
    parent: dict[frozenset[int], tuple[frozenset[int] | None, int]] = {start: (None, -1)}
    best_g = {start: 0}
    # Priority: A* (f, h, tie); GBFS (h, g, tie); BFS is A* with h = 0 (FIFO by tie counter).
    def key(g: int, hv: float) -> tuple:
        return (hv, g) if method == "gbfs" else (g + hv, hv)

    frontier = [(*key(0, h0), next(counter), 0, start)]
    closed: set[frozenset[int]] = set()
    expansions = 0
    while frontier:
        *_, g, s = heapq.heappop(frontier)
        if s in closed:
            continue
        if is_goal(s):
            return _result(task, parent, s, start_atoms, expansions, t0, admissible)
        closed.add(s)
        expansions += 1
        if expansions > max_expansions:
            raise PlanningFailed(f"{problem.name}: no plan within {max_expansions} expansions")
        if timeout_s is not None and expansions % 256 == 0 and time.perf_counter() - t0 > timeout_s:
            raise PlanningFailed(f"{problem.name}: no plan within {timeout_s:.0f} s")
        for i, t in task.successors(s):
            ng = g + 1
            if t in closed or best_g.get(t, INF) <= ng:
                continue
            ht = h(t)
            if ht == INF:
                continue
            best_g[t] = ng
            parent[t] = (s, i)
            heapq.heappush(frontier, (*key(ng, ht), next(counter), ng, t))
    raise PlanningFailed(f"{problem.name}: the goal is unreachable (search space exhausted)")


def random_optimal_plan(
    problem: Problem, rng: random.Random, init: frozenset[Atom] | None = None
) -> tuple[GroundAction, ...]:
    """A shortest plan in a random order: from each state, one of the actions that begin a shortest plan.

    A task's reference plan is one order among several equally short ones (put the bowl on the cabinet
    first or last); a planner may choose any of them, so demonstrations should cover them all. Each
    step draws uniformly among the applicable actions whose successor is one step closer to the goal
    (distances from A* + LM-cut, which is optimal). Raises :class:`PlanningFailed` if there is no plan.
    """
    distances: dict[frozenset[Atom], int] = {}

    def distance(state: frozenset[Atom]) -> int | None:
        if state not in distances:
            try:
                distances[state] = len(plan(problem, init=state))
            except PlanningFailed:
                distances[state] = -1
        return None if distances[state] < 0 else distances[state]

    state = problem.init if init is None else init
    left = distance(state)
    if left is None:
        raise PlanningFailed(f"{problem.name}: the goal is unreachable from the given state")
    chosen: list[GroundAction] = []
    while left > 0:
        closer = [a for a in problem.applicable(state) if distance(a.apply(state)) == left - 1]
        action = rng.choice(closer)  # never empty: the first action of a shortest plan is one of them
        chosen.append(action)
        state, left = action.apply(state), left - 1
    return tuple(chosen)


def _result(task, parent, s, start_atoms, expansions, t0, admissible) -> PlanResult:
    acts: list[GroundAction] = []
    while True:
        prev, i = parent[s]
        if prev is None:
            break
        acts.append(task.actions[i])
        s = prev
    acts.reverse()
    states = [start_atoms]
    for a in acts:
        states.append(a.apply(states[-1]))
    return PlanResult(tuple(acts), tuple(states), expansions, time.perf_counter() - t0, admissible)
