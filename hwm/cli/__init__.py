"""The ``hwm`` command line. Each subsystem registers its own subcommands here.

Building the parser stays cheap (no torch, mujoco or numpy-heavy imports): ``hwm --help`` and every
``hwm COMMAND --help`` answer at once; the commands import what they need when they run.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from hwm import __version__
from hwm.errors import HwmError

# Modules that define ``register(subparsers)``; a missing optional one is skipped.
SUBCOMMAND_MODULES = ("hwm.cli.logic", "hwm.cli.sim", "hwm.cli.data", "hwm.cli.train_eval", "hwm.cli.benchmark",
                      "hwm.cli.config", "hwm.cli.demo")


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
    loud = parser.add_mutually_exclusive_group()
    loud.add_argument("-v", "--verbose", dest="log_verbose", action="store_true",
                      help="log debug messages too (default: info)")
    loud.add_argument("-q", "--quiet", dest="log_quiet", action="store_true",
                      help="log only warnings and errors")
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


def setup_logging(verbose: bool = False, quiet: bool = False) -> None:
    """Log records of ``hwm`` (and warnings of everything else) through rich, on stderr: INFO by default,
    DEBUG with ``--verbose``, WARNING with ``--quiet``."""
    from rich.console import Console
    from rich.logging import RichHandler

    level = logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO
    handler = RichHandler(console=Console(stderr=True), show_path=verbose, rich_tracebacks=False,
                          log_time_format="[%X]")
    logging.basicConfig(level=logging.WARNING, format="%(message)s", handlers=[handler], force=True)
    logging.getLogger("hwm").setLevel(level)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_verbose, args.log_quiet)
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
