"""Named config presets (``micro`` / ``tiny`` / ``paper``) with typed, checked overrides, shared by every model.

A preset is one config dataclass (``pick_preset``) or a dict of config parts, ``model`` / ``training`` /
``inference`` (``pick_parts``, which routes each override to the part that has the field)."""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

from hwm.configs import apply_overrides, route_overrides
from hwm.errors import HwmError

C = TypeVar("C")


def pick_preset(presets: Mapping[str, C], name: str, overrides: Mapping[str, Any], what: str) -> C:
    """A copy of ``presets[name]`` with ``overrides`` applied; unknown presets, fields and wrong types are errors."""
    if name not in presets:
        raise HwmError(f"unknown {what} preset {name!r}; choose from {sorted(presets)}")
    return apply_overrides(copy.deepcopy(presets[name]), overrides)


def check_unique_fields(classes: Mapping[str, type]) -> None:
    """Refuse config parts that share a field name: ``--set NAME=VALUE`` must name exactly one field."""
    seen: dict[str, str] = {}
    for part, cls in classes.items():
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.name in seen:
                raise TypeError(f"config field {f.name!r} is in both the {seen[f.name]} and the {part} part")
            seen[f.name] = part


def pick_parts(presets: Mapping[str, Mapping[str, Any]], name: str, overrides: Mapping[str, Any],
               what: str) -> dict[str, Any]:
    """Copies of the config parts of ``presets[name]`` with each override routed to the part that has the
    field (names are unique across the parts); unknown presets, fields and wrong types are errors."""
    if name not in presets:
        raise HwmError(f"unknown {what} preset {name!r}; choose from {sorted(presets)}")
    return route_overrides(copy.deepcopy(dict(presets[name])), overrides, what)
