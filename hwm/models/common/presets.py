"""Named config presets (``micro`` / ``tiny`` / ``paper``) with checked overrides, shared by every model."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, replace
from typing import Any, TypeVar

from hwm.errors import HwmError

C = TypeVar("C")


def pick_preset(presets: Mapping[str, C], name: str, overrides: Mapping[str, Any], what: str) -> C:
    """A copy of ``presets[name]`` with ``overrides`` applied; unknown names and fields are loud errors."""
    if name not in presets:
        raise HwmError(f"unknown {what} preset {name!r}; choose from {sorted(presets)}")
    base = presets[name]
    bad = sorted(set(overrides) - {f.name for f in fields(base)})  # type: ignore[arg-type]
    if bad:
        raise HwmError(f"unknown {what} config field(s) {bad}")
    return replace(base, **overrides)  # type: ignore[type-var]
