"""Checking atoms against a problem, and plans against the domain's preconditions and invariants."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from hwm.errors import CodecError, PlanError
from hwm.logic.core import Atom, GroundAction, Problem, did_you_mean
from hwm.logic.invariants import conflicts, mutex_groups


def check_atoms(problem: Problem, atoms: Iterable[Atom], where: str) -> None:
    """Raise :class:`CodecError` naming the first atom with an unknown predicate/object or bad type."""
    domain = problem.domain
    for atom in sorted(atoms):
        pred = domain.predicates.get(atom.predicate)
        if pred is None:
            raise CodecError(
                f"{where}: unknown predicate in {atom}"
                f"{did_you_mean(atom.predicate, domain.predicates)}; "
                f"the domain has {sorted(domain.predicates)}"
            )
        if pred.arity != len(atom.args):
            raise CodecError(
                f"{where}: {atom.predicate} takes {pred.arity} arguments, {atom} has {len(atom.args)}"
            )
        for arg, typ in zip(atom.args, pred.param_types, strict=True):
            if arg not in problem.objects:
                raise CodecError(
                    f"{where}: unknown object {arg!r} in {atom}{did_you_mean(arg, problem.objects)}"
                )
            if not domain.is_subtype(problem.objects[arg], typ):
                raise CodecError(
                    f"{where}: in {atom}, {arg!r} is a {problem.objects[arg]} but must be a {typ}"
                )


@dataclass(frozen=True)
class PlanCheck:
    """Outcome of simulating a plan symbolically."""

    valid: bool  # every action applicable in turn, every state free of mutually exclusive atoms
    reaches_goal: bool
    states: tuple[frozenset[Atom], ...]  # X_0 .. X_k for the valid prefix
    # 0-based index of the first action that is inapplicable or leads to a contradictory state;
    # None when every step is fine or the initial state itself is contradictory.
    failed_step: int | None = None
    message: str = ""
    conflict: tuple[Atom, ...] = ()  # the mutually exclusive atoms that hold together, if any

    @property
    def ok(self) -> bool:
        return self.valid and self.reaches_goal


def check_plan(
    problem: Problem, plan: Sequence[GroundAction], init: frozenset[Atom] | None = None
) -> PlanCheck:
    """Simulate ``plan`` from ``init`` (default: the problem's); say which step and atom fail.

    Besides the preconditions, every state (the initial one included) must be free of mutually
    exclusive atoms (:mod:`hwm.logic.invariants`): a contradictory state satisfies preconditions it
    should not, e.g. (handempty) next to (grasped a) lets a second object be picked.
    """
    groups = mutex_groups(problem.domain)
    state = problem.init if init is None else init
    states = [state]
    found = conflicts(state, groups)
    if found:
        return PlanCheck(False, False, tuple(states), None, f"initial state: {found[0]}", found[0].atoms)
    for i, action in enumerate(plan):
        missing = action.missing_preconditions(state)
        if missing:
            atoms = ", ".join(str(a) if hold else f"(not {a})" for a, hold in missing)
            msg = f"step {i + 1} {action}: precondition {atoms} does not hold"
            return PlanCheck(False, False, tuple(states), i, msg)
        state = action.apply(state)
        found = conflicts(state, groups)
        if found:
            msg = f"step {i + 1} {action}: leads to a contradictory state: {found[0]}"
            return PlanCheck(False, False, tuple(states), i, msg, found[0].atoms)
        states.append(state)
    reached = problem.is_goal(state)
    msg = "" if reached else "plan ends without the goal: missing " + ", ".join(
        str(a) for a in sorted(problem.goal - state)
    )
    return PlanCheck(True, reached, tuple(states), None, msg)


def validate_plan(
    problem: Problem, plan: Sequence[GroundAction], init: frozenset[Atom] | None = None
) -> tuple[frozenset[Atom], ...]:
    """Like :func:`check_plan` but raises :class:`PlanError`; returns the visited states."""
    result = check_plan(problem, plan, init)
    if not result.ok:
        raise PlanError(result.message)
    return result.states
