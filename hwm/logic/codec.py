"""The one canonical text form of atoms, states, goals, actions and plans, and its strict parser.

Grammar (this is what the language model reads and writes)::

    name   := [a-z][a-z0-9_-]*
    term   := "(" name (" " name)* ")"          an atom or an action, e.g. (on butter_1 table)
    state  := term (" " term)*  |  "(none)"     atoms sorted, single spaces; "(none)" if empty
    plan   := term (" " term)*                  actions in execution order

Canonical output sorts a state's atoms. The parser accepts atoms of a state in any order but is
otherwise strict: no extra whitespace, no upper case, no duplicates. Errors show the column.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

from hwm.errors import CodecError
from hwm.logic.core import Atom, GroundAction, Problem

EMPTY_STATE = "(none)"
_NAME = re.compile(r"[a-z][a-z0-9_-]*")


def is_name(text: str) -> bool:
    """True if ``text`` can name an object, predicate or action in the canonical form."""
    return isinstance(text, str) and _NAME.fullmatch(text) is not None


# ----------------------------------------------------------------------------- formatting
def format_term(name: str, args: Iterable[str] = ()) -> str:
    return "(" + " ".join((name, *args)) + ")"


def format_atom(atom: Atom) -> str:
    return format_term(atom.predicate, atom.args)


def format_state(atoms: Iterable[Atom]) -> str:
    """Canonical text of a state or goal: sorted atoms joined by single spaces."""
    items = sorted(set(atoms))
    return " ".join(format_atom(a) for a in items) if items else EMPTY_STATE


def format_action(action: GroundAction | tuple[str, tuple[str, ...]]) -> str:
    name, args = (action.name, action.args) if isinstance(action, GroundAction) else action
    return format_term(name, args)


def format_plan(actions: Iterable[GroundAction | tuple[str, tuple[str, ...]]]) -> str:
    return " ".join(format_action(a) for a in actions)


# ----------------------------------------------------------------------------- parsing
def _fail(text: str, pos: int, what: str) -> CodecError:
    caret = " " * pos + "^"
    return CodecError(f"{what} at column {pos + 1}:\n  {text}\n  {caret}")


def _parse_terms(text: str, kind: str) -> list[tuple[str, tuple[str, ...], int]]:
    """Split ``text`` into terms; returns (name, args, start column) for each."""
    if not isinstance(text, str):
        raise CodecError(f"expected {kind} text, got {type(text).__name__}")
    if text == "":
        raise CodecError(f"empty {kind} text")
    terms: list[tuple[str, tuple[str, ...], int]] = []
    pos, n = 0, len(text)
    while True:
        if pos >= n or text[pos] != "(":
            raise _fail(text, pos, f"malformed {kind}: expected '('")
        start = pos
        pos += 1
        names: list[str] = []
        while True:
            m = _NAME.match(text, pos)
            if not m:
                ch = text[pos] if pos < n else "end of text"
                hint = " (names are lower case: [a-z][a-z0-9_-]*)" if ch.isalpha() else ""
                raise _fail(text, pos, f"malformed {kind}: expected a name, found {ch!r}{hint}")
            names.append(m.group())
            pos = m.end()
            if pos < n and text[pos] == " ":
                pos += 1
                continue
            if pos < n and text[pos] == ")":
                pos += 1
                break
            ch = text[pos] if pos < n else "end of text"
            raise _fail(text, pos, f"malformed {kind}: expected ' ' or ')', found {ch!r}")
        terms.append((names[0], tuple(names[1:]), start))
        if pos == n:
            return terms
        if text[pos] != " ":
            raise _fail(text, pos, f"malformed {kind}: expected one space between terms")
        pos += 1


def parse_atom(text: str, problem: Problem | None = None) -> Atom:
    terms = _parse_terms(text, "atom")
    if len(terms) != 1:
        raise _fail(text, terms[1][2], "expected exactly one atom")
    atom = Atom(terms[0][0], terms[0][1])
    if problem is not None:
        from hwm.logic.validate import check_atoms

        check_atoms(problem, [atom], "atom")
    return atom


def parse_state(text: str, problem: Problem | None = None) -> frozenset[Atom]:
    """Parse a state or goal; with ``problem``, also check predicates, objects and types."""
    if text == EMPTY_STATE:
        return frozenset()
    atoms: dict[Atom, int] = {}
    for name, args, col in _parse_terms(text, "state"):
        atom = Atom(name, args)
        if atom in atoms:
            raise _fail(text, col, f"duplicate atom {format_atom(atom)}")
        atoms[atom] = col
    if problem is not None:
        from hwm.logic.validate import check_atoms

        check_atoms(problem, atoms, "state")
    return frozenset(atoms)


def parse_action_ref(text: str) -> tuple[str, tuple[str, ...]]:
    """Parse ``(name arg ...)`` without a problem to ground it against."""
    terms = _parse_terms(text, "action")
    if len(terms) != 1:
        raise _fail(text, terms[1][2], "expected exactly one action")
    return terms[0][0], terms[0][1]


def parse_action(text: str, problem: Problem) -> GroundAction:
    name, args = parse_action_ref(text)
    return _ground(problem, name, args, text)


def parse_plan(text: str, problem: Problem) -> list[GroundAction]:
    """Parse a plan into ground actions (type-checked; applicability is checked by validate)."""
    return [_ground(problem, name, args, text, col) for name, args, col in _parse_terms(text, "plan")]


def _ground(problem: Problem, name: str, args: tuple[str, ...], text: str, col: int = 0):
    from hwm.errors import PlanError

    try:
        return problem.action(name, args)
    except PlanError as err:
        raise _fail(text, col, str(err)) from None
