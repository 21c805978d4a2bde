"""Benchmark metrics as functions of a sequence of logical states X_0 .. X_T (docs/architecture.md).

- Success: every goal atom holds in the final state.
- Q-Score: the fraction of the reference plan's steps achieved in order. Step j counts at the
  first time t at which its effect holds (its Add atoms are true and its Del atoms false) after the
  time of the latest earlier *counted* step it depends on, i.e. that shares its moved object or its
  drawer (pick X before put-in X; put-in X drawer before close drawer). Steps on different objects
  may happen in either order, so a valid plan that moves the objects in another order than the
  reference still scores 1. A step that never shows is skipped, not fatal. X_0 never counts. Pick
  and place are separate steps.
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
    counted: list[bool] = []
    times: list[int | None] = []
    for j, step in enumerate(reference_plan):
        after = max((times[i] for i in range(j) if times[i] is not None and _depends(reference_plan[i], step)),
                    default=0)
        t = next((t for t in range(after + 1, len(states)) if step.effect_holds(states[t])), None)
        counted.append(t is not None)
        times.append(t)
    return QScore(sum(counted) / len(reference_plan), tuple(counted), tuple(times))


def _depends(a: GroundAction, b: GroundAction) -> bool:
    """b must come after a: one acts on the other's object (the moved object, or the drawer)."""
    return bool(a.args and b.args and (a.args[0] in b.args or b.args[0] in a.args))
