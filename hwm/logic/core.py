"""Atoms, states, action schemas and ground actions (docs/architecture.md).

A logical state X is a frozenset of ground atoms. A ground action a is applicable in X iff its
positive preconditions are in X and its negative ones are not; then X' = (X \\ Del) ∪ Add.
Atoms are NamedTuples: hashing them is as cheap as hashing a tuple, which the planner relies on.
"""

from __future__ import annotations

import difflib
import itertools
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple


class Atom(NamedTuple):
    """A ground atom p(o1..ok), e.g. ``Atom("on", ("butter_1", "table"))``."""

    predicate: str
    args: tuple[str, ...] = ()

    def __str__(self) -> str:
        return "(" + " ".join((self.predicate, *self.args)) + ")"


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """A ``" (did you mean 'x'?)"`` suffix for error messages, or ``""``."""
    close = difflib.get_close_matches(word, list(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


@dataclass(frozen=True)
class Predicate:
    name: str
    param_types: tuple[str, ...]

    @property
    def arity(self) -> int:
        return len(self.param_types)


@dataclass(frozen=True)
class Literal:
    """A schema-level literal: predicate over parameter names (``?o``) or constants."""

    predicate: str
    terms: tuple[str, ...]
    positive: bool = True

    def ground(self, binding: Mapping[str, str]) -> Atom:
        return Atom(self.predicate, tuple(binding.get(t, t) for t in self.terms))


@dataclass(frozen=True)
class ActionSchema:
    name: str
    parameters: tuple[tuple[str, str], ...]  # (variable name with '?', type)
    precondition: tuple[Literal, ...]
    effect: tuple[Literal, ...]

    def ground(self, args: tuple[str, ...]) -> GroundAction:
        if len(args) != len(self.parameters):
            raise ValueError(f"{self.name} takes {len(self.parameters)} arguments, got {len(args)}")
        binding = {var: arg for (var, _), arg in zip(self.parameters, args, strict=True)}
        pos = frozenset(lit.ground(binding) for lit in self.precondition if lit.positive)
        neg = frozenset(lit.ground(binding) for lit in self.precondition if not lit.positive)
        add = frozenset(lit.ground(binding) for lit in self.effect if lit.positive)
        delete = frozenset(lit.ground(binding) for lit in self.effect if not lit.positive)
        return GroundAction(self.name, args, pos, neg, add, delete - add)


@dataclass(frozen=True)
class GroundAction:
    """A ground action with its precondition (positive and negative) and effects."""

    name: str
    args: tuple[str, ...]
    pre: frozenset[Atom]
    pre_neg: frozenset[Atom]
    add: frozenset[Atom]
    delete: frozenset[Atom]

    def applicable(self, state: frozenset[Atom]) -> bool:
        return self.pre <= state and self.pre_neg.isdisjoint(state)

    def apply(self, state: frozenset[Atom]) -> frozenset[Atom]:
        return (state - self.delete) | self.add

    def effect_holds(self, state: frozenset[Atom]) -> bool:
        """True when this action's effect is visible in ``state`` (used by the Q-Score)."""
        return self.add <= state and self.delete.isdisjoint(state)

    def missing_preconditions(self, state: frozenset[Atom]) -> list[tuple[Atom, bool]]:
        """(atom, should_hold) for every precondition that fails in ``state``, sorted."""
        missing = [(a, True) for a in self.pre if a not in state]
        missing += [(a, False) for a in self.pre_neg if a in state]
        return sorted(missing)

    @property
    def key(self) -> tuple[str, tuple[str, ...]]:
        return (self.name, self.args)

    def __str__(self) -> str:
        return "(" + " ".join((self.name, *self.args)) + ")"


@dataclass(frozen=True)
class Domain:
    name: str
    types: Mapping[str, str | None]  # type -> parent type (None for roots, "object" implied)
    predicates: Mapping[str, Predicate]
    actions: Mapping[str, ActionSchema]
    source: str = "<domain>"

    def is_subtype(self, child: str, parent: str) -> bool:
        t: str | None = child
        while t is not None:
            if t == parent:
                return True
            t = self.types.get(t)
        return parent == "object"


@dataclass
class Problem:
    """Objects with types, an initial state and a goal (a set of atoms that must hold)."""

    domain: Domain
    objects: dict[str, str]  # name -> type
    init: frozenset[Atom]
    goal: frozenset[Atom]
    name: str = "problem"
    _ground: tuple[GroundAction, ...] | None = field(default=None, repr=False, compare=False)

    def objects_of(self, type_name: str) -> list[str]:
        return sorted(o for o, t in self.objects.items() if self.domain.is_subtype(t, type_name))

    def ground_actions(self) -> tuple[GroundAction, ...]:
        """All type-correct ground actions, in a fixed (sorted) order for reproducibility."""
        if self._ground is None:
            acts: list[GroundAction] = []
            for schema in sorted(self.domain.actions.values(), key=lambda s: s.name):
                pools = [self.objects_of(t) for _, t in schema.parameters]
                for args in itertools.product(*pools):
                    acts.append(schema.ground(tuple(args)))
            self._ground = tuple(acts)
        return self._ground

    def action(self, name: str, args: tuple[str, ...]) -> GroundAction:
        """Ground one action by name, checking the schema exists and argument types fit."""
        from hwm.errors import PlanError

        schema = self.domain.actions.get(name)
        if schema is None:
            raise PlanError(
                f"unknown action {name!r}{did_you_mean(name, self.domain.actions)}; "
                f"the domain has {sorted(self.domain.actions)}"
            )
        if len(args) != len(schema.parameters):
            raise PlanError(
                f"action {name} takes {len(schema.parameters)} arguments "
                f"({' '.join(v + ' - ' + t for v, t in schema.parameters)}), got {len(args)}"
            )
        for (var, typ), arg in zip(schema.parameters, args, strict=True):
            if arg not in self.objects:
                raise PlanError(
                    f"unknown object {arg!r} in ({name} {' '.join(args)}){did_you_mean(arg, self.objects)}"
                )
            if not self.domain.is_subtype(self.objects[arg], typ):
                raise PlanError(
                    f"object {arg!r} is a {self.objects[arg]}, but {var} of {name} must be a {typ}"
                )
        return schema.ground(args)

    def applicable(self, state: frozenset[Atom]) -> Iterator[GroundAction]:
        return (a for a in self.ground_actions() if a.applicable(state))

    def is_goal(self, state: frozenset[Atom]) -> bool:
        return self.goal <= state

    def candidate_atoms(self) -> list[Atom]:
        """Every type-correct ground atom of this problem (the label space of state estimation)."""
        atoms: list[Atom] = []
        for pred in sorted(self.domain.predicates.values(), key=lambda p: p.name):
            pools = [self.objects_of(t) for t in pred.param_types]
            atoms.extend(Atom(pred.name, tuple(args)) for args in itertools.product(*pools))
        return atoms


def apply(state: frozenset[Atom], action: GroundAction) -> frozenset[Atom]:
    """X' = (X \\ Del) ∪ Add, after checking applicability."""
    from hwm.errors import PlanError

    if not action.applicable(state):
        missing = ", ".join(
            f"{a}" if hold else f"(not {a})" for a, hold in action.missing_preconditions(state)
        )
        raise PlanError(f"{action} is not applicable: precondition {missing} does not hold")
    return action.apply(state)
