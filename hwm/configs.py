"""Typed config dataclasses: field docs, typed overrides and a printable reference.

Every config in ``hwm`` is a dataclass whose fields carry a one-line *attribute docstring*, the string
literal written right under the field (the convention tyro and simple-parsing read too)::

    num_layers: int = 4
    \"\"\"Transformer layers of every expert.\"\"\"

``field_docs`` reads them from the source, ``coerce`` turns a command-line value into the field's
type (or says which type it wanted), and ``describe`` gives the rows ``hwm config show`` prints.

A field's valid range is declared once, next to the field, and checked whenever a config is built::

    steps: int = ranged(6000, lo=1)
    \"\"\"Optimizer steps.\"\"\"

A config dataclass that derives from :class:`Checked` runs :func:`check_fields` when it is built (presets,
``--set`` overrides through ``apply_overrides``, recipes, a checkpoint's ``config.json``, the Python API): a
value of the wrong type, a NaN or infinity, or a value outside its field's range is a :class:`ConfigError`
naming the class, the field, the range and the value.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import inspect
import json
import math
import numbers
import textwrap
import types
import typing
from collections.abc import Mapping
from functools import cache
from typing import Any, TypeVar, Union

from hwm.errors import HwmError

C = TypeVar("C")


class ConfigError(HwmError):
    """An unknown config field, or a value of the wrong type for its field."""


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstring of each field of ``cls`` (and of its dataclass bases)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass) or klass is object:
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, [*body[1:], None], strict=True):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                    and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def undocumented(cls: type) -> list[str]:
    """Fields of ``cls`` that have no attribute docstring (a test keeps this empty)."""
    docs = field_docs(cls)
    return [f.name for f in dataclasses.fields(cls) if f.name not in docs]


@cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)  # cached: every config built resolves its class's hints


def type_name(tp: Any) -> str:
    """A short readable name of a field's type: ``int``, ``list[int]``, ``str | None``, ``'a' | 'b'``."""
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " | ".join(type_name(a) for a in typing.get_args(tp))
    if origin is not None:
        args = ", ".join(type_name(a) for a in typing.get_args(tp))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if tp is type(None):
        return "None"
    if tp is Ellipsis:
        return "..."
    return getattr(tp, "__name__", str(tp))


_NOT = object()


def _convert(tp: Any, value: Any) -> Any:
    """``value`` as type ``tp``, or ``_NOT``. Strings from the command line are parsed as JSON first."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null")):
            return None if type(None) in args else _NOT
        for arg in args:  # the first member that takes the value wins (int before float, ...)
            if arg is type(None):
                continue
            out = _convert(arg, value)
            if out is not _NOT:
                return out
        return _NOT
    if origin is typing.Literal:
        return value if value in typing.get_args(tp) else _NOT
    if isinstance(value, str) and tp is not str:
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            if tp is bool and value.lower() in ("true", "false", "yes", "no", "on", "off"):
                return value.lower() in ("true", "yes", "on")
            return _NOT
    if tp is bool:
        return value if isinstance(value, bool) else _NOT
    if tp is int:
        return value if isinstance(value, int) and not isinstance(value, bool) else _NOT
    if tp is float:
        return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else _NOT
    if tp is str:
        return value if isinstance(value, str) else _NOT
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            return _NOT
        (arg, *_) = typing.get_args(tp) or (Any,)
        items = [_convert(arg, v) for v in value]
        return _NOT if any(v is _NOT for v in items) else origin(items)
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            return _NOT
        args = typing.get_args(tp)
        if not args:
            return value
        items = {k: _convert(args[1], v) for k, v in value.items()}
        return _NOT if any(v is _NOT for v in items.values()) else items
    return value


def coerce(cls: type, name: str, value: Any) -> Any:
    """``value`` converted to the type of field ``name`` of ``cls``; a clear error names the type wanted."""
    hints = _hints(cls)
    if name not in hints or name not in {f.name for f in dataclasses.fields(cls)}:
        raise ConfigError(unknown_field_message(cls, name))
    out = _convert(hints[name], value)
    if out is _NOT:
        raise ConfigError(f"{cls.__name__}.{name} takes {type_name(hints[name])}, got {value!r}")
    return out


# ------------------------------------------------------------------------------------------------ ranges

RANGE = "range"  # the key of a field's Range in its dataclasses.field metadata
SEED_MAX = 2**32 - 1  # numpy's legacy seeding and most simulators take 32-bit seeds (as hwm.cli.args.SEED_MAX)


def _number(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


@dataclasses.dataclass(frozen=True)
class Range:
    """The values a numeric field may take: ``lo <= value <= hi`` (``lo_open`` / ``hi_open``: strictly);
    None is unbounded. On a list field it bounds every item."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def holds(self, value: float) -> bool:
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return self.hi is None or (value < self.hi if self.hi_open else value <= self.hi)

    def __str__(self) -> str:
        if self.lo is not None and self.hi is not None:
            return (f"in {'(' if self.lo_open else '['}{_number(self.lo)}, {_number(self.hi)}"
                    f"{')' if self.hi_open else ']'}")
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {_number(self.lo)}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {_number(self.hi)}"
        return "any number"


def bounds(lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           hi_open: bool = False) -> dict[str, Range]:
    """Field metadata declaring a :class:`Range`, for ``dataclasses.field(..., metadata=bounds(lo=1))`` where
    the field needs ``field`` itself (a ``default_factory``; ruff's RUF009 on a mutable or union type)."""
    return {RANGE: Range(lo, hi, lo_open, hi_open)}


def ranged(default: Any, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           hi_open: bool = False) -> Any:
    """A dataclass field with a default whose values must lie in a :class:`Range` (:func:`check_fields`)."""
    return dataclasses.field(default=default, metadata=bounds(lo, hi, lo_open, hi_open))


def positive(default: Any = dataclasses.MISSING) -> Any:
    """A field whose value must be > 0 (learning rates, scales)."""
    return ranged(default, lo=0, lo_open=True)


def fraction(default: Any = dataclasses.MISSING, *, hi_open: bool = False) -> Any:
    """A field whose value must be in [0, 1] (``hi_open``: [0, 1), e.g. a dropout, where 1 drops everything)."""
    return ranged(default, lo=0, hi=1, hi_open=hi_open)


def seed_field(default: int = 0) -> Any:
    """A seed: a whole number in [0, SEED_MAX]."""
    return ranged(default, lo=0, hi=SEED_MAX)


def field_range(cls: type, name: str) -> Range | None:
    """The range declared for field ``name`` of ``cls`` (None: no range)."""
    f = {f.name: f for f in dataclasses.fields(cls)}.get(name)
    return f.metadata.get(RANGE) if f is not None else None


def _is_a(tp: Any, value: Any) -> bool:
    """Whether ``value`` already is of type ``tp`` (no conversion; an int is a float). Types other than
    the plain ones (protocols, classes) are not checked."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return True
    if origin in (Union, types.UnionType):
        return any(_is_a(arg, value) for arg in typing.get_args(tp))
    if origin is typing.Literal:
        return value in typing.get_args(tp)
    if tp is type(None):
        return value is None
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:  # numbers.Integral: numpy integers too
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, numbers.Real) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if origin in (list, tuple) or tp in (list, tuple):
        if not isinstance(value, list | tuple):
            return False
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return not args or all(_is_a(args[0], v) for v in value)
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            return False
        args = typing.get_args(tp)
        return not args or all(_is_a(args[0], k) and _is_a(args[1], v) for k, v in value.items())
    return True


def _not_finite(value: Any) -> bool:
    if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):  # bool is Integral
        return not math.isfinite(value)
    if isinstance(value, list | tuple):
        return any(_not_finite(v) for v in value)
    if isinstance(value, dict):
        return any(_not_finite(v) for v in value.values())
    return False


def value_problem(cls: type, name: str, value: Any) -> str | None:
    """What is wrong with ``value`` for field ``name`` of ``cls`` (its type, a NaN or infinity, its range),
    or None. The field must exist (``coerce`` names an unknown one)."""
    hint = _hints(cls).get(name, Any)
    where = f"{cls.__name__}.{name}"
    if not _is_a(hint, value):
        return f"{where} takes {type_name(hint)}, got {value!r}"
    if _not_finite(value):
        return f"{where} must be a finite number, got {value!r}"
    rng = field_range(cls, name)
    if rng is None or value is None or isinstance(value, bool):
        return None
    items = value if isinstance(value, list | tuple) else [value]
    if all(not isinstance(v, numbers.Real) or rng.holds(v) for v in items):
        return None
    each = " (every item)" if isinstance(value, list | tuple) else ""
    return f"{where} must be {rng}{each}, got {value!r}"


def check_value(cls: type, name: str, value: Any) -> None:
    """Refuse ``value`` for field ``name`` of ``cls`` (see :func:`value_problem`) with a ConfigError."""
    if name not in {f.name for f in dataclasses.fields(cls)}:
        raise ConfigError(unknown_field_message(cls, name))
    problem = value_problem(cls, name, value)
    if problem:
        raise ConfigError(problem)


def check_fields(obj: Any) -> None:
    """Refuse a dataclass instance any of whose fields has the wrong type, a NaN or infinity, or a value
    outside the range declared next to it (:func:`ranged`): a ConfigError naming the first such field."""
    cls = type(obj)
    for f in dataclasses.fields(obj):
        problem = value_problem(cls, f.name, getattr(obj, f.name))
        if problem:
            raise ConfigError(problem)


class Checked:
    """Base of config dataclasses: building one runs :func:`check_fields`. A subclass with its own
    ``__post_init__`` calls ``super().__post_init__()`` first, so that its checks see well-typed values."""

    def __post_init__(self) -> None:
        check_fields(self)


def unknown_field_message(cls: type, name: str) -> str:
    names = [f.name for f in dataclasses.fields(cls)]
    close = difflib.get_close_matches(name, names, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return f"{cls.__name__} has no field {name!r}{hint} (`hwm config show` lists them)"


def apply_overrides(cfg: C, overrides: Mapping[str, Any]) -> C:
    """A copy of ``cfg`` with each override converted to its field's type (unknown fields are errors)."""
    cls = type(cfg)
    values = {k: coerce(cls, k, v) for k, v in overrides.items()}
    out = dataclasses.replace(cfg, **values)  # type: ignore[type-var]
    if not isinstance(out, Checked):  # a Checked config checked itself when replace built it
        check_fields(out)
    return out


def describe(cfg: Any) -> list[tuple[str, str, str, str]]:
    """Rows (field, type, value, doc) of a config instance, in declaration order; a field's range ends its doc."""
    cls = type(cfg)
    docs, hints = field_docs(cls), _hints(cls)
    return [(f.name, type_name(hints[f.name]), json.dumps(getattr(cfg, f.name)), _with_range(docs.get(f.name, ""), f))
            for f in dataclasses.fields(cls)]


def _with_range(doc: str, f: dataclasses.Field) -> str:
    rng = f.metadata.get(RANGE)
    return f"{doc} Must be {rng}.".strip() if rng is not None else doc


def route_overrides(parts: Mapping[str, Any], overrides: Mapping[str, Any], what: str = "") -> dict[str, Any]:
    """``parts`` ({part name: config}) with each override applied, typed, to the one part that has the field.

    A model's parts keep their field names distinct (``hwm.models.common.presets.check_unique_fields``), so
    ``--set lr=3e-4`` needs no part prefix."""
    owner = {f.name: part for part, cfg in parts.items() for f in dataclasses.fields(cfg)}
    for key in overrides:
        if key not in owner:
            close = difflib.get_close_matches(key, list(owner), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ConfigError(f"the {what + ' ' if what else ''}config has no field {key!r}{hint} "
                              "(`hwm config show` lists them)")
    return {part: apply_overrides(cfg, {k: v for k, v in overrides.items() if owner[k] == part})
            for part, cfg in parts.items()}
