"""Benchmark metrics as functions of a sequence of logical states X_0 .. X_T (DESIGN §1.7).

- Success: every goal atom holds in the final state.
- Q-Score: the fraction of the reference plan's steps achieved in order. Step j counts at the
  first time t after the previous *counted* step's time at which its effect holds (its Add atoms
  are true and its Del atoms false); a step that never shows is skipped, not fatal. X_0 never counts.
  Pick and place are separate steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from hwm.logic.core import Atom, GroundAction


def success(states: Sequence[frozenset[Atom]], goal: frozenset[Atom]) -> bool:
    if not states:
        raise ValueError("success() needs at least one state")
    return goal <= states[-1]


@dataclass(frozen=True)
class QScore:
    score: float  # counted steps / plan length
    counted: tuple[bool, ...]  # per reference step
    times: tuple[int | None, ...]  # index into states at which each counted step showed


def q_score(states: Sequence[frozenset[Atom]], reference_plan: Sequence[GroundAction]) -> QScore:
    if not reference_plan:
        raise ValueError("q_score() needs a non-empty reference plan")
    last = 0
    counted: list[bool] = []
    times: list[int | None] = []
    for step in reference_plan:
        t = next((t for t in range(last + 1, len(states)) if step.effect_holds(states[t])), None)
        counted.append(t is not None)
        times.append(t)
        if t is not None:
            last = t
    return QScore(sum(counted) / len(reference_plan), tuple(counted), tuple(times))
