"""The ``hwm`` command line. Each subsystem registers its own subcommands here."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from hwm import __version__
from hwm.errors import HwmError

# Modules that define ``register(subparsers)``; a missing optional one is skipped.
SUBCOMMAND_MODULES = ("hwm.cli.logic", "hwm.cli.sim", "hwm.cli.data", "hwm.cli.train_eval", "hwm.cli.demo")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hwm",
        description=(
            "H-WM: a hierarchical world model for long-horizon robot manipulation. A logical world "
            "model plans in PDDL space, a visual world model turns each step into a latent subgoal, "
            "and a guided VLA executes it. Run `hwm COMMAND --help` for each command."
        ),
    )
    parser.add_argument("--version", action="version", version=f"hwm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            # Skip a subsystem that is not there; a missing dependency *inside* it is a real error.
            if err.name is None or not name.startswith(err.name):
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except HwmError as err:
        print(f"hwm {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
