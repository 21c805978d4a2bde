"""Mutually exclusive atoms: groups of atoms of which at most one holds in any state of the world.

The planner and the plan simulator only apply actions; they never ask whether a state makes sense.
A state with (handempty) and (grasped butter_1) lets ``pick`` add a second held object, and every
later state inherits the contradiction. This table is the one place that says which atoms exclude
each other; the task loader checks a task's init and goal with it and ``check_plan`` checks every
state along a plan. :func:`unpreserved` proves against a domain's action schemas that its actions
keep each group (the tests run it on the shipped domain), so a consistent start stays consistent.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from hwm.logic.core import ActionSchema, Atom, Domain, Literal


@dataclass(frozen=True)
class MutexGroup:
    """At most one atom of the group holds per instance.

    ``members`` are (predicate, key positions): the arguments at the key positions pick the instance,
    e.g. ``("on", (0,))`` puts (on butter_1 table) in the instance of butter_1. Key positions ``()``
    make one instance for the whole state (the gripper).
    """

    name: str
    members: tuple[tuple[str, tuple[int, ...]], ...]
    rule: str  # what the group says, for error messages

    def key(self, atom: Atom) -> tuple[str, ...] | None:
        """The instance ``atom`` belongs to, or None if it is not a member."""
        for pred, positions in self.members:
            if atom.predicate == pred and all(i < len(atom.args) for i in positions):
                return tuple(atom.args[i] for i in positions)
        return None


# The tabletop domain's groups (hwm/logic/assets/tabletop.pddl). Why each holds there:
TABLETOP: tuple[MutexGroup, ...] = (
    # pick and take-out need (handempty) and delete it when they add (grasped ?o); place and put-in
    # delete (grasped ?o) when they add (handempty): the gripper is empty or holds exactly one object.
    MutexGroup("hand", (("handempty", ()), ("grasped", ())), "the gripper is empty or holds one object"),
    # Every action that puts ?o somewhere (on, in, grasped) deletes the atom saying where it was.
    MutexGroup("place", (("on", (0,)), ("in", (0,)), ("grasped", (0,))),
               "an object is in one place at a time"),
    # open-drawer needs (closed ?d) and deletes it; close-drawer needs (open ?d) and deletes it.
    MutexGroup("drawer", (("open", (0,)), ("closed", (0,))), "a drawer is either open or closed"),
)

# Domain name -> its groups. A domain not listed here has no invariants to check. The libero domain is the
# tabletop one plus a stove's turned-on, which excludes nothing (off is its absence).
MUTEX_GROUPS: dict[str, tuple[MutexGroup, ...]] = {"tabletop": TABLETOP, "libero": TABLETOP}


@dataclass(frozen=True)
class Conflict:
    """Atoms of one group instance that hold together although at most one may."""

    group: MutexGroup
    atoms: tuple[Atom, ...]  # sorted, at least two

    def __str__(self) -> str:
        names = [str(a) for a in self.atoms]
        listed = ", ".join(names[:-1]) + " and " + names[-1]
        both = "both hold" if len(names) == 2 else "hold together"
        return f"{listed} cannot {both}: {self.group.rule}"


def mutex_groups(domain: Domain) -> tuple[MutexGroup, ...]:
    """The groups of ``domain`` (by name) whose predicates it declares."""
    return tuple(
        g for g in MUTEX_GROUPS.get(domain.name, ())
        if all(pred in domain.predicates for pred, _ in g.members)
    )


def conflicts(atoms: Iterable[Atom], groups: Iterable[MutexGroup]) -> list[Conflict]:
    """Every group instance in which more than one of ``atoms`` holds, in group then instance order."""
    atoms = sorted(set(atoms))
    out: list[Conflict] = []
    for group in groups:
        by_key: dict[tuple[str, ...], list[Atom]] = {}
        for atom in atoms:
            key = group.key(atom)
            if key is not None:
                by_key.setdefault(key, []).append(atom)
        out += [Conflict(group, tuple(found)) for _, found in sorted(by_key.items()) if len(found) > 1]
    return out


def first_conflict(atoms: Iterable[Atom], domain: Domain) -> Conflict | None:
    """The first :class:`Conflict` among ``atoms`` under ``domain``'s groups, or None."""
    found = conflicts(atoms, mutex_groups(domain))
    return found[0] if found else None


def _key_terms(group: MutexGroup, lit: Literal) -> tuple[str, ...] | None:
    return group.key(Atom(lit.predicate, lit.terms))


def _schema_breaks(schema: ActionSchema, group: MutexGroup) -> str | None:
    # An action keeps "at most one" if every member it adds replaces a member of the same instance
    # that its precondition requires and its effect deletes (each such member replaced once).
    required = {lit for lit in schema.precondition if lit.positive}
    deleted = {(lit.predicate, lit.terms) for lit in schema.effect if not lit.positive}
    consumed: set[Literal] = set()
    for add in (lit for lit in schema.effect if lit.positive):
        key = _key_terms(group, add)
        if key is None or add in required:
            continue
        swap = [
            pre for pre in sorted(required, key=lambda p: (p.predicate, p.terms))
            if pre not in consumed and (pre.predicate, pre.terms) in deleted
            and _key_terms(group, pre) == key
        ]
        if not swap:
            atom = "(" + " ".join((add.predicate, *add.terms)) + ")"
            return f"{schema.name} adds {atom} without deleting another {group.name} atom it requires"
        consumed.add(swap[0])
    return None


def unpreserved(domain: Domain, groups: Iterable[MutexGroup] | None = None) -> list[str]:
    """Why ``domain``'s actions may break a group (empty when every action keeps every group)."""
    groups = mutex_groups(domain) if groups is None else tuple(groups)
    out = []
    for group in groups:
        for schema in sorted(domain.actions.values(), key=lambda s: s.name):
            reason = _schema_breaks(schema, group)
            if reason:
                out.append(f"{group.name}: {reason}")
    return out
