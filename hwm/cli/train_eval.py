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
    _register_recipe(tsub)


def _register_recipe(tsub: argparse._SubParsersAction) -> None:
    from hwm.cli import args as types
    from hwm.cli.args import add_threads_argument, add_workers_argument

    p = tsub.add_parser(
        "recipe", help="rebuild a set of packaged checkpoints from one recipe file (stages, seeds, budgets)",
        description="Run the stages of a recipe (recipes/*.yaml, docs/recipes.md) in order: data, traces, "
        "features, training, recovery rounds, packaging. Each stage writes OUT/<stage>-<key>/ (the key hashes its "
        "resolved config and inputs); a finished stage is skipped on a rerun and an interrupted one resumes. The "
        "whole file is validated first; --dry-run stops there and prints each train stage's parameter count.",
        epilog="example: hwm train recipe recipes/micro.yaml --out runs/recipes/micro")
    p.add_argument("recipe", type=types.input_file, help="the recipe file (YAML)")
    p.add_argument("--out", type=types.output_dir, default=None,
                   help="working folder (default runs/recipes/RECIPE_NAME)")
    p.add_argument("--only", nargs="+", default=None, metavar="STAGE",
                   help="run only these stages; the others they read must be done in --out or packaged in --from")
    p.add_argument("--from", dest="from_dir", type=types.input_dir, default=None, metavar="FOLDER",
                   help="with --only: a train stage whose component is packaged in FOLDER (e.g. checkpoints/tiny) "
                   "is taken from it")
    p.add_argument("--partial", action="store_true",
                   help="a package stage leaves out the components whose stages are neither done, run nor in --from "
                   "(a rebuild in progress, packaged so that a later --from reads what is done) instead of refusing")
    p.add_argument("--install", action="store_true",
                   help="then copy each package stage given with --only to its `path` (e.g. checkpoints/tiny), "
                   "replacing that folder")
    p.add_argument("--dry-run", action="store_true",
                   help="resolve and validate every stage and print parameter counts; run nothing, load no weights")
    add_threads_argument(p)
    add_workers_argument(p, "data-generation workers")
    p.set_defaults(func=_cmd_recipe)


def _cmd_recipe(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hwm.training.recipe import (
        RunOptions,
        describe,
        format_seconds,
        install,
        load_recipe,
        parameter_count,
        plan,
        run_recipe,
    )

    recipe = load_recipe(args.recipe)
    out = args.out or Path("runs/recipes") / recipe.name
    plans = plan(recipe, out, args.only, args.from_dir, args.partial)
    todo = [p for p in plans if p.source == "run"]
    total = sum(p.seconds or 0.0 for p in todo)
    gpu = any(p.seconds is None for p in todo)
    print(f"recipe {recipe.name} ({args.recipe}): {len(plans)} stages, {len(todo)} to run, in {out}")
    print("times are rough estimates for a 2-core CPU from the recorded tiny runs")
    for p in plans:
        state = {"run": format_seconds(p.seconds), "done": "done", "from": f"from {p.folder}",
                 "skip": "not needed"}[p.source]
        line = f"  {p.stage.name:24s} {describe(p):60s} {state}"
        if args.dry_run and p.stage.kind == "train":
            n, how = parameter_count(recipe, p.stage)
            line += f"\n  {'':24s}   {n / 1e6:,.2f}M parameters ({how})"
        print(line)
    print(f"estimated total: {format_seconds(total)}" + (" + the GPU-scale stages" if gpu else ""))
    if args.dry_run:
        print("dry run: every stage resolved and validated; nothing ran")
        return 0
    plans = run_recipe(recipe, out, args.only, args.from_dir, RunOptions(threads=args.threads, workers=args.workers),
                       args.partial)
    for p in plans:
        if p.stage.kind == "package" and p.source == "done":
            print(f"packaged checkpoints: {p.folder} (also {out / p.stage.name})")
            if args.install and (not args.only or p.stage.name in args.only):
                print(f"installed in {install(p)}")
    return 0
