"""``hwm train MODEL`` and ``hwm eval MODEL``: each component registers its own subcommand.

``hwm eval`` evaluates one component; the benchmark of whole methods is ``hwm benchmark``."""

from __future__ import annotations

import argparse
import importlib
import sys

from hwm.errors import HwmError

TRAINABLE = ("hwm.cli.lwm", "hwm.cli.encoder", "hwm.cli.vla", "hwm.cli.vwm",
             "hwm.cli.state")


class _BenchmarkFlag(argparse.Action):
    """A benchmark flag given to ``hwm eval``: one line that says where it went, exit status 2."""

    def __init__(self, option_strings, dest, **kwargs):
        kwargs["nargs"] = 0 if option_strings[0] in ("--list", "--report-only") else "?"
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"hwm eval: error: {option_string} belongs to the benchmark, now `hwm benchmark` "
              f"(e.g. hwm benchmark {option_string} ...); `hwm eval MODEL` evaluates one component",
              file=sys.stderr)
        raise SystemExit(2)


def _no_model(args: argparse.Namespace) -> int:
    raise HwmError("name the component to evaluate (hwm eval MODEL --help); the benchmark of whole methods "
                   "is `hwm benchmark`")


def register(sub: argparse._SubParsersAction) -> None:
    from hwm.cli.benchmark import BENCHMARK_ONLY_FLAGS

    train = sub.add_parser("train", help="train a component (lwm, vwm, vla, encoder, state)",
                           description="Train one H-WM component. `hwm config show MODEL` lists its settings.")
    tsub = train.add_subparsers(dest="model", metavar="MODEL", required=True)
    evaluate = sub.add_parser(
        "eval", help="evaluate one trained component (lwm, vwm, vla, encoder, state)",
        description="Evaluate one trained component on held-out data. The benchmark of whole methods "
                    "(methods x suites in the simulator) is `hwm benchmark`.")
    for flag in BENCHMARK_ONLY_FLAGS:
        evaluate.add_argument(flag, action=_BenchmarkFlag, dest=f"_benchmark_{flag[2:].replace('-', '_')}")
    evaluate.set_defaults(func=_no_model)
    esub = evaluate.add_subparsers(dest="model", metavar="MODEL", required=False)
    for name in TRAINABLE:
        module = importlib.import_module(name)
        module.register_train(tsub)
        module.register_eval(esub)
