"""Label space of state estimation: a scene's candidate atoms, and structured decoding of probabilities."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache

from hwm.logic.codec import format_atom, parse_atom
from hwm.logic.core import Atom


def candidate_atoms(task: str) -> list[str]:
    """Every type-correct ground atom over the task's objects (canonical text, sorted): the scene's label space.
    ``task``: a built-in or a LIBERO task name (a LIBERO task's symbolic problem needs no LIBERO install)."""
    from hwm.sim.backends import task_backend

    return sorted(format_atom(a) for a in task_backend(task).load_task(task).problem().candidate_atoms())


@lru_cache(maxsize=2)
def global_atoms(symbols: str = "builtin") -> tuple[str, ...]:
    """The union of all built-in tasks' candidate atoms: one fixed output space for the tiny classifier
    (``symbols="libero"``: and of LIBERO's tasks)."""
    from hwm.tasks import list_tasks

    out: set[str] = set()
    names = list_tasks()
    if symbols == "libero":
        from hwm.sim.backends import get_backend

        names = names + get_backend("libero").list_tasks()
    for t in names:
        out |= set(candidate_atoms(t))
    return tuple(sorted(out))


def _atom(text: str) -> Atom:
    return parse_atom(text)


def structured_decode(probs: Mapping[str, float], candidates: Sequence[str]) -> list[str]:
    """A consistent state from per-atom probabilities. At rest each movable object is in exactly one place
    (on a surface, in a container, or grasped), the hand is empty iff nothing is grasped, and each drawer is
    open or closed: take the most probable option of each such group; other atoms by threshold 0.5."""
    atoms = [_atom(c) for c in candidates]
    chosen: list[str] = []
    where: dict[str, list[tuple[float, str]]] = {}
    drawers: dict[str, list[tuple[float, str]]] = {}
    rest: list[str] = []
    for text, a in zip(candidates, atoms, strict=True):
        if a.predicate in ("on", "in", "grasped"):
            where.setdefault(a.args[0], []).append((probs[text], text))
        elif a.predicate in ("open", "closed"):
            drawers.setdefault(a.args[0], []).append((probs[text], text))
        elif a.predicate != "handempty":
            rest.append(text)
    for options in where.values():
        chosen.append(max(options)[1])
    for options in drawers.values():  # a basket is a container too, but never open or closed
        best = max(options)
        if best[0] >= 0.5:
            chosen.append(best[1])
    if "(handempty)" in candidates and not any(c.startswith("(grasped ") for c in chosen):
        chosen.append("(handempty)")
    chosen += [t for t in rest if probs[t] >= 0.5]
    return sorted(chosen)
