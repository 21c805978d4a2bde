"""``hwm train MODEL`` and ``hwm eval MODEL``: each model package registers its own subcommand."""

from __future__ import annotations

import argparse
import importlib

TRAINABLE = ("hwm.cli.lwm", "hwm.cli.encoder", "hwm.cli.vla", "hwm.cli.vwm",
             "hwm.cli.state")


def register(sub: argparse._SubParsersAction) -> None:
    train = sub.add_parser("train", help="train a component (lwm, ...)", description="Train one H-WM component.")
    tsub = train.add_subparsers(dest="model", metavar="MODEL", required=True)
    from hwm.cli.benchmark import EXAMPLE, add_benchmark_arguments, run_benchmark_cli

    evaluate = sub.add_parser(
        "eval", help="run the benchmark (methods x suites), or evaluate one component (lwm, ...)",
        description="Without MODEL: run methods x suites x held-out episodes in the simulator and write "
                    "results.json, a Table-1 Markdown table and a chart. With MODEL: evaluate one component.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_benchmark_arguments(evaluate)
    evaluate.set_defaults(func=run_benchmark_cli)
    esub = evaluate.add_subparsers(dest="model", metavar="MODEL", required=False)
    for name in TRAINABLE:
        module = importlib.import_module(name)
        module.register_train(tsub)
        module.register_eval(esub)
