"""Reading the format-1 ``config.json`` (one flat dataclass) of checkpoints saved before the config parts."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from hwm.models.io import split_legacy


def legacy_converter(classes: Mapping[str, type], derived: tuple[str, ...], removed: Mapping[str, Any],
                     absent: Mapping[str, Any] | None = None) -> Callable[[dict], dict]:
    """A ``load_parts`` legacy function: ``absent`` gives the value a field held in checkpoints whose flat
    config predates the field (their files lack the key), then ``split_legacy`` sorts the fields into parts,
    moves ``derived`` keys to ``derived`` and drops (or refuses) ``removed`` options."""
    def convert(flat: dict) -> dict:
        return split_legacy({**(absent or {}), **flat}, classes, derived, removed)

    return convert
