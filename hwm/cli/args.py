"""Command-line pieces every ``hwm train MODEL`` command shares: config overrides, threads, run control.

``--threads``: measured on the shared 2-core machine while another job held one core, the tiny vwm
trained at 8.9 s/step with torch's default 2 threads and at 0.47 s/step (batch 32) with 1 thread;
oversubscribed intra-op threads spin at every barrier. Use 1 whenever the other core is busy.
"""

from __future__ import annotations

import argparse
import json

from hwm.errors import HwmError

THREADS_HELP = "torch CPU threads (default: torch's; 1 is much faster when another job uses the other core)"


def parse_overrides(items: list[str]) -> dict:
    """``key=value`` pairs; values parsed as JSON when possible (numbers, booleans, lists)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise HwmError(f"--set expects key=value, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def set_threads(n: int | None) -> None:
    if n:
        import torch

        torch.set_num_threads(n)


def add_training_arguments(p: argparse.ArgumentParser, checkpoint_every: int,
                           preset_help: str = "micro, tiny or paper") -> None:
    """--preset, --set, --max-minutes, --checkpoint-every, --no-resume and --threads."""
    p.add_argument("--preset", default="tiny", help=preset_help)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    p.add_argument("--max-minutes", type=float, default=None, help="stop (and checkpoint) after this long")
    p.add_argument("--checkpoint-every", type=int, default=checkpoint_every)
    p.add_argument("--no-resume", action="store_true")
    p.add_argument("--threads", type=int, default=None, help=THREADS_HELP)
