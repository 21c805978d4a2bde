"""Named config presets (``micro`` / ``tiny`` / ``paper``) with typed, checked overrides, shared by every model."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from hwm.configs import apply_overrides
from hwm.errors import HwmError

C = TypeVar("C")


def pick_preset(presets: Mapping[str, C], name: str, overrides: Mapping[str, Any], what: str) -> C:
    """A copy of ``presets[name]`` with ``overrides`` applied; unknown presets, fields and wrong types are errors."""
    if name not in presets:
        raise HwmError(f"unknown {what} preset {name!r}; choose from {sorted(presets)}")
    return apply_overrides(presets[name], overrides)
