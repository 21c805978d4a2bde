"""Reading PDDL with the ``pddl`` library and turning it into our typed structures.

We support the STRIPS fragment with typing and negative preconditions, which is what the tabletop
domain needs; anything else is rejected with the file and the construct named.
"""

from __future__ import annotations

import functools
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import pddl
from lark.exceptions import LarkError
from pddl.logic.base import And, Not
from pddl.logic.predicates import Predicate as PddlPredicate
from pddl.parser.domain import DomainParser
from pddl.parser.problem import ProblemParser

from hwm.errors import DomainError
from hwm.logic.core import ActionSchema, Atom, Domain, Literal, Predicate, Problem

DEFAULT_DOMAIN = "tabletop"


@functools.cache
def _domain_parser() -> DomainParser:
    # Building the lark parser is most of the cost of pddl.parse_domain (~80 ms); reuse it.
    return DomainParser()


@functools.cache
def _problem_parser() -> ProblemParser:
    return ProblemParser()


def _parse(parser: DomainParser | ProblemParser, text: str) -> Any:
    # The pddl library sets sys.tracebacklimit = 0 while it parses and, when parsing fails, leaves it at 0: every
    # later traceback in the process would print no frames. Put it back whatever happens.
    old = getattr(sys, "tracebacklimit", _UNSET)
    try:
        return parser(text)
    finally:
        if old is _UNSET:
            if hasattr(sys, "tracebacklimit"):
                del sys.tracebacklimit
        else:
            sys.tracebacklimit = old


_UNSET = object()


def _term_names(pred: PddlPredicate) -> tuple[str, ...]:
    return tuple(("?" + t.name) if type(t).__name__ == "Variable" else t.name for t in pred.terms)


def _literals(formula: object, where: str, allow_negative: bool = True) -> tuple[Literal, ...]:
    if formula is None:
        return ()
    parts = formula.operands if isinstance(formula, And) else (formula,)
    out: list[Literal] = []
    for part in parts:
        if isinstance(part, PddlPredicate):
            out.append(Literal(part.name, _term_names(part), True))
        elif isinstance(part, Not) and isinstance(part.argument, PddlPredicate):
            if not allow_negative:
                raise DomainError(f"{where}: negative literal {part} not allowed here")
            out.append(Literal(part.argument.name, _term_names(part.argument), False))
        else:
            raise DomainError(
                f"{where}: unsupported construct {part!r}; hwm supports conjunctions of "
                "(possibly negated) atoms only"
            )
    # Sort for reproducibility: the pddl library's containers are unordered.
    return tuple(sorted(out, key=lambda lit: (lit.predicate, lit.terms, lit.positive)))


def _one_type(tags: frozenset[str], where: str) -> str:
    if len(tags) > 1:
        raise DomainError(f"{where}: 'either' types are not supported ({sorted(tags)})")
    return next(iter(tags)) if tags else "object"


def _convert_domain(d: pddl.core.Domain, source: str) -> Domain:
    types = {str(k): (str(v) if v is not None else None) for k, v in d.types.items()}
    predicates: dict[str, Predicate] = {}
    for p in sorted(d.predicates, key=lambda p: p.name):
        ptypes = tuple(_one_type(t.type_tags, f"{source}: predicate {p.name}") for t in p.terms)
        predicates[p.name] = Predicate(p.name, ptypes)
    actions: dict[str, ActionSchema] = {}
    for a in sorted(d.actions, key=lambda a: a.name):
        where = f"{source}: action {a.name}"
        params = tuple(("?" + v.name, _one_type(v.type_tags, where)) for v in a.parameters)
        pre = _literals(a.precondition, where + " precondition")
        eff = _literals(a.effect, where + " effect")
        for lit in pre + eff:
            if lit.predicate not in predicates:
                raise DomainError(f"{where}: unknown predicate {lit.predicate!r}")
        actions[a.name] = ActionSchema(a.name, params, pre, eff)
    return Domain(name=d.name, types=types, predicates=predicates, actions=actions, source=source)


def _parse_error(path: str, err: Exception) -> DomainError:
    # lark's messages carry "line N, column M"; keep the first lines, drop the parser internals.
    msg = str(err).strip().splitlines()
    head = " ".join(line.strip() for line in msg[:3])
    return DomainError(f"{path}: malformed PDDL: {head}")


def _read(path: str) -> str:
    try:
        return Path(path).read_bytes().decode("utf-8")
    except OSError as err:
        raise DomainError(f"{path}: cannot read the PDDL file: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise DomainError(f"{path}: not UTF-8 text (byte 0x{err.object[err.start]:02x} at offset "
                          f"{err.start})") from None


def load_domain(path: str | Path) -> Domain:
    """Parse a PDDL domain file into a :class:`Domain`; errors name the file and line."""
    path = str(path)
    if not Path(path).is_file():
        raise DomainError(f"PDDL domain file not found: {path}")
    try:
        parsed = _parse(_domain_parser(), _read(path))
    except (LarkError, ValueError, AssertionError) as err:
        raise _parse_error(path, err) from None
    return _convert_domain(parsed, path)


@functools.cache
def builtin_domain(name: str = DEFAULT_DOMAIN) -> Domain:
    """The packaged domain (parsed once per process: parsing costs ~10 ms)."""
    res = resources.files("hwm.logic") / "assets" / f"{name}.pddl"
    if not res.is_file():
        raise DomainError(f"no built-in domain {name!r}")
    with resources.as_file(res) as p:
        return load_domain(p)


def builtin_domains() -> list[str]:
    """The names of the packaged domains (``hwm/logic/assets/*.pddl``)."""
    return sorted(p.name.removesuffix(".pddl") for p in (resources.files("hwm.logic") / "assets").iterdir()
                  if p.name.endswith(".pddl"))


def load_problem(path: str | Path, domain: Domain) -> Problem:
    """Parse a PDDL problem file against ``domain``; refuse mutually exclusive atoms in init or goal."""
    from hwm.logic.invariants import first_conflict
    from hwm.logic.validate import check_atoms

    path = str(path)
    if not Path(path).is_file():
        raise DomainError(f"PDDL problem file not found: {path}")
    try:
        parsed = _parse(_problem_parser(), _read(path))
    except (LarkError, ValueError, AssertionError) as err:
        raise _parse_error(path, err) from None
    objects = {o.name: _one_type(o.type_tags, f"{path}: object {o.name}") for o in parsed.objects}
    init = frozenset(
        Atom(a.name, tuple(t.name for t in a.terms))
        for a in parsed.init
        if isinstance(a, PddlPredicate)
    )
    goal = frozenset(Atom(lit.predicate, lit.terms) for lit in _literals(parsed.goal, path, False))
    problem = Problem(domain, objects, init, goal, name=parsed.name)
    check_atoms(problem, init, f"{path}: init")
    check_atoms(problem, goal, f"{path}: goal")
    for where, atoms in (("init", init), ("goal", goal)):
        conflict = first_conflict(atoms, domain)
        if conflict:
            raise DomainError(f"{path}: {where}: {conflict}")
    return problem


def problem_to_pddl(problem: Problem) -> str:
    """PDDL text of a problem, e.g. for an external planner such as Fast Downward."""
    by_type: dict[str, list[str]] = {}
    for obj, typ in sorted(problem.objects.items()):
        by_type.setdefault(typ, []).append(obj)
    objs = "\n    ".join(" ".join(names) + " - " + typ for typ, names in sorted(by_type.items()))
    init = "\n    ".join(str(a) for a in sorted(problem.init))
    goal = " ".join(str(a) for a in sorted(problem.goal))
    return (
        f"(define (problem {problem.name.replace('/', '-')})\n  (:domain {problem.domain.name})\n"
        f"  (:objects\n    {objs})\n  (:init\n    {init})\n  (:goal (and {goal})))\n"
    )
