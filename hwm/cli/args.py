"""Command-line pieces every ``hwm train MODEL`` / ``hwm eval MODEL`` command shares: config overrides,
threads, run control.

``--threads`` defaults to the cores this process may run on. When other jobs share the machine, give
fewer: measured on a 2-core machine while another job held one core, the tiny vwm trained at 8.9 s/step
with 2 threads and at 0.47 s/step (batch 32) with 1; oversubscribed intra-op threads spin at every barrier.
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from hwm.errors import HwmError


def default_threads() -> int:
    """The cores this process may run on (its CPU affinity), else the machine's core count."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


THREADS_HELP = (f"torch CPU threads (default: the cores this process may use, {default_threads()} here; "
                "give fewer when other jobs share the machine)")


def workers_help(what: str = "parallel worker processes") -> str:
    return f"{what} (default: the cores this process may use, {default_threads()} here)"


def set_help(model: str = "MODEL") -> str:
    return (f"override a config field, typed as the field is (repeatable); `hwm config show {model}` lists "
            "the fields with their types, preset values and docs")


def parse_overrides(items: list[str]) -> dict:
    """``key=value`` pairs; values parsed as JSON when possible (numbers, booleans, lists)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise HwmError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def typed_overrides(model: str, preset: str, items: list[str]) -> dict[str, Any]:
    """``--set`` items as {field: value of the field's type}, checked against ``model``'s configuration
    (hwm.models.registry): a value of the wrong type is refused with the field's type, an unknown key
    with the closest field names."""
    raw = parse_overrides(items)
    if not raw:
        return raw
    from hwm.configs import route_overrides
    from hwm.models.registry import config_module

    parts = route_overrides(config_module(model).config_parts(preset), raw, model)  # routed, typed, checked
    return {k: next(getattr(p, k) for p in parts.values() if k in p.__dataclass_fields__) for k in raw}


def set_threads(n: int | None) -> None:
    if n:
        import torch

        torch.set_num_threads(n)


def add_training_arguments(p: argparse.ArgumentParser, checkpoint_every: int,
                           preset_help: str = "micro, tiny or paper", model: str = "MODEL") -> None:
    """--preset, --set, --max-minutes, --checkpoint-every, --no-resume and --threads."""
    p.add_argument("--preset", default="tiny", help=f"{preset_help} (default tiny)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help=set_help(model))
    p.add_argument("--max-minutes", type=float, default=None, help="stop (and checkpoint) after this long")
    p.add_argument("--checkpoint-every", type=int, default=checkpoint_every,
                   help=f"optimizer steps between checkpoints (default {checkpoint_every})")
    p.add_argument("--no-resume", action="store_true", help="start afresh even if --out has checkpoints")
    p.add_argument("--threads", type=int, default=default_threads(), help=THREADS_HELP)
