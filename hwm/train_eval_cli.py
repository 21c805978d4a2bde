"""``hwm train MODEL`` and ``hwm eval MODEL``: each model package registers its own subcommand."""

from __future__ import annotations

import argparse
import importlib

TRAINABLE = ("hwm.models.lwm.cli", "hwm.models.encoder.cli")


def register(sub: argparse._SubParsersAction) -> None:
    train = sub.add_parser("train", help="train a component (lwm, ...)", description="Train one H-WM component.")
    tsub = train.add_subparsers(dest="model", metavar="MODEL", required=True)
    evaluate = sub.add_parser("eval", help="evaluate a component (lwm, ...)",
                              description="Evaluate one H-WM component on held-out data.")
    esub = evaluate.add_subparsers(dest="model", metavar="MODEL", required=True)
    for name in TRAINABLE:
        module = importlib.import_module(name)
        module.register_train(tsub)
        module.register_eval(esub)
