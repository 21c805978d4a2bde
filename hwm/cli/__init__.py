"""The ``hwm`` command line. Each subsystem registers its own subcommands here.

Building the parser stays cheap (no torch, mujoco or numpy-heavy imports): ``hwm --help`` and every
``hwm COMMAND --help`` answer at once; the commands import what they need when they run.

One error path (docs/cli.md, "Errors and exit codes"): bad input of any kind, found while parsing, when the command
starts (``hwm.cli.args.check_startup``) or while it runs (``HwmError``, a path the system refuses), is one line
``hwm COMMAND: error: ...`` and exit status 2; a bug is one line naming it and exit status 1, its traceback only
with ``--verbose``; an interrupt is exit status 130.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

from hwm import __version__
from hwm.cli.args import Parser, check_startup, command_prog
from hwm.errors import one_line, user_message

# Modules that define ``register(subparsers)``; a missing optional one is skipped.
SUBCOMMAND_MODULES = ("hwm.cli.logic", "hwm.cli.sim", "hwm.cli.data", "hwm.cli.train_eval", "hwm.cli.benchmark",
                      "hwm.cli.config", "hwm.cli.demo")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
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
                      help="log debug messages too, and print the traceback of an internal error (default: info)")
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
    """Run one command line; the exit status: 0 ok, 1 a failed check or a bug, 2 bad input, 130 interrupted."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)  # a bad value: one line and SystemExit(2), from Parser.error
    except Exception as err:  # a bug in an argument type or check is reported like any other bug
        words = sys.argv[1:] if argv is None else list(argv)
        return report_error("hwm", argparse.Namespace(log_verbose="-v" in words or "--verbose" in words), err)
    setup_logging(args.log_verbose, args.log_quiet)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    prog = command_prog(args)
    try:
        check_startup(args)  # inputs exist, outputs can be written: before anything runs
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `hwm tasks | head`: the reader left; nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except Exception as err:
        return report_error(prog, args, err)


def report_error(prog: str, args: argparse.Namespace, err: Exception) -> int:
    """One line on stderr for ``err``: exit status 2 for bad input, 1 for a bug (its traceback with --verbose)."""
    message = user_message(err)
    if isinstance(err, UnicodeDecodeError):
        message = one_line(_undecodable_input(args) or message or "")
    if message is not None:
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2
    if args.log_verbose:
        traceback.print_exception(err)
    where = "above" if args.log_verbose else "with `hwm --verbose " + prog.removeprefix("hwm ") + " ...`"
    print(f"{prog}: internal error (a bug in hwm, please report it): {type(err).__name__}: "
          f"{one_line(str(err))[:500]}; the traceback is {where}", file=sys.stderr)
    return 1


def _undecodable_input(args: argparse.Namespace) -> str | None:
    """Which file given on the command line is not UTF-8 text (a UnicodeDecodeError does not say)."""
    values: list = []
    for v in vars(args).values():
        values += v if isinstance(v, list | tuple) else [v]
    for v in values:
        if not isinstance(v, str | Path) or not str(v) or "\0" in str(v):
            continue
        text = str(v)[1:] if isinstance(v, str) and v.startswith("@") else v
        path = Path(text)
        try:
            if not path.is_file() or path.stat().st_size > 64 * 2**20:
                continue
            path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as bad:
            return (f"{path}: not UTF-8 text (byte 0x{bad.object[bad.start]:02x} at offset {bad.start}); save it "
                    "as UTF-8")
        except OSError:
            continue
    return None


def console() -> None:
    """The ``hwm`` executable: :func:`main`, then exit. After a Ctrl-C it exits at once: the workers it killed
    can take seconds to be reaped on a busy machine, and every result is already written (atomically)."""
    rc = main()
    if rc == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    sys.exit(rc)


if __name__ == "__main__":
    console()
