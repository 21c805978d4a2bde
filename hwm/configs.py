"""Typed config dataclasses: field docs, typed overrides and a printable reference.

Every config in ``hwm`` is a dataclass whose fields carry a one-line *attribute docstring*, the string
literal written right under the field (the convention tyro and simple-parsing read too)::

    num_layers: int = 4
    \"\"\"Transformer layers of every expert.\"\"\"

``field_docs`` reads them from the source, ``coerce`` turns a command-line value into the field's
type (or says which type it wanted), and ``describe`` gives the rows ``hwm config show`` prints.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import inspect
import json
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


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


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


def unknown_field_message(cls: type, name: str) -> str:
    names = [f.name for f in dataclasses.fields(cls)]
    close = difflib.get_close_matches(name, names, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return f"{cls.__name__} has no field {name!r}{hint} (`hwm config show` lists them)"


def apply_overrides(cfg: C, overrides: Mapping[str, Any]) -> C:
    """A copy of ``cfg`` with each override converted to its field's type (unknown fields are errors)."""
    cls = type(cfg)
    values = {k: coerce(cls, k, v) for k, v in overrides.items()}
    return dataclasses.replace(cfg, **values)  # type: ignore[type-var]


def describe(cfg: Any) -> list[tuple[str, str, str, str]]:
    """Rows (field, type, value, doc) of a config instance, in declaration order."""
    cls = type(cfg)
    docs, hints = field_docs(cls), _hints(cls)
    return [(f.name, type_name(hints[f.name]), json.dumps(getattr(cfg, f.name)), docs.get(f.name, ""))
            for f in dataclasses.fields(cls)]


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
