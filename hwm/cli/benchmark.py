"""``hwm benchmark``: methods × suites × held-out episodes in the simulator (``hwm eval MODEL`` evaluates one
component)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hwm.cli import args as types
from hwm.cli.args import add_backend_argument, default_threads, workers_help
from hwm.errors import HwmError

EXAMPLE = """examples:
  hwm benchmark --methods hwm,logic-guided,llm-guided,vla --suite loho --episodes 20
  hwm benchmark --methods expert --suite short --episodes 5 --out runs/eval/expert
  hwm benchmark --methods hwm --suite loho --set state=true      # plan from the true state
  hwm benchmark --list                                            # the methods and what they run
  hwm benchmark --methods hwm,logic-guided --out runs/eval/x --report-only   # the table so far
  hwm benchmark --backend libero --methods expert --suite libero-loho --episodes 20 --out runs/eval/libero
"""


def add_benchmark_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--methods", default="hwm,logic-guided,llm-guided,vla",
                   help="comma-separated methods (see --list); default: the paper's four rows")
    p.add_argument("--suite", default=None,
                   help="task suite (loho, loho-long, short; libero-loho with --backend libero) or comma-separated "
                   "suites and task names (default: loho, or libero-loho with --backend libero)")
    p.add_argument("--episodes", type=types.positive_int, default=20,
                   help="held-out episodes per method and task (default 20)")
    p.add_argument("--split", choices=("eval", "valid"), default="eval",
                   help="layout seeds: eval (held out, for reported figures) or valid (for choosing runtime "
                   "options such as completion_steps without looking at the eval layouts)")
    p.add_argument("--first-seed", type=types.seed, default=None,
                   help="first layout seed of the split (default: the split's first, 2000000 for eval)")
    p.add_argument("--workers", type=types.positive_int, default=default_threads(), help=workers_help())
    p.add_argument("--videos", type=types.non_negative_int, default=1,
                   help="episodes per method and task with a video (default 1)")
    p.add_argument("--checkpoints", default=types.default_checkpoints(),
                   help="folder of trained components (default: checkpoints/tiny, shipped in the repository)")
    p.add_argument("--out", type=types.output_dir, default=Path("runs/eval/benchmark"),
                   help="output folder (resumable)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", type=types.method_option,
                   help="method option (repeatable): runtime (state=true, replan=true, replan_on=hand-empty, "
                        "replan_from=step, subtask_steps=600, completion_steps=10, retry_after=200, retry_from=home, "
                        "max_retries=2), planner search (beam_width=2, "
                        "best_of=1) or policy inference (n_action_steps=2, num_denoise_steps=5); an unknown key is "
                        "an error")
    add_backend_argument(p, "to evaluate in")
    p.add_argument("--list", action="store_true", help="list the methods and exit")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: write the table, chart and results.json from the episodes already in --out "
                   "(an interrupted or still running evaluation; the caption gives the episodes per cell)")
    p.add_argument("--force-new", action="store_true",
                   help="start afresh in --out even if it holds episodes made with other --set options or other "
                   "checkpoint files (refused otherwise, see OUT/run.json): the old episodes, tables and run.json "
                   "are moved to OUT/replaced-TIME/, not deleted")


# The flags only the benchmark has: given to `hwm eval`, they mean the old spelling of `hwm benchmark`.
BENCHMARK_ONLY_FLAGS = ("--methods", "--suite", "--list", "--report-only", "--videos", "--first-seed")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "benchmark", help="run methods x suites x held-out episodes in the simulator (Table 1)",
        description="Run each method on each task of the suites for held-out layout seeds, in parallel and "
                    "resumably, and write results.json, a Table-1 Markdown table and a chart. To evaluate one "
                    "trained component instead, use `hwm eval MODEL`.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_benchmark_arguments(p)
    p.add_check(check_seeds)
    p.add_check(check_checkpoints, startup=True)
    p.set_defaults(func=run_benchmark_cli)


def check_seeds(args: argparse.Namespace) -> str | None:
    """--first-seed and the episodes after it stay inside the split's seed range (held out means held out)."""
    from hwm.seeds import RANGES

    r = RANGES[args.split]
    if args.first_seed is not None and (args.first_seed not in r or args.first_seed + args.episodes - 1 not in r):
        return (f"--first-seed {args.first_seed}: the {args.split} seeds of {args.episodes} episodes from it must lie "
                f"in [{r.start}, {r.stop})")
    return None


def check_checkpoints(args: argparse.Namespace) -> str | None:
    """A method with learned parts reads its components from --checkpoints: the folder must be there."""
    from hwm.cli.demo import NO_CHECKPOINTS

    needs = [m for m in (m.strip() for m in args.methods.split(",")) if m and m not in NO_CHECKPOINTS]
    if args.list or args.report_only or not needs or Path(args.checkpoints).is_dir():
        return None
    return (f"--checkpoints {args.checkpoints}: no such folder, and {', '.join(needs)} need trained components; "
            "they ship in checkpoints/tiny of the hwm repository (or use --methods expert)")



def run_benchmark_cli(args: argparse.Namespace) -> int:
    from hwm.evaluation.harness import BenchmarkConfig, run_benchmark
    from hwm.runtime.methods import METHODS
    from hwm.seeds import RANGES

    if args.list:
        for name, (doc, _) in METHODS.items():
            print(f"{name:18s} {doc}")
        return 0
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise HwmError(f"unknown method(s) {unknown}; choose from {sorted(METHODS)}")
    from hwm.sim.backends import BUILTIN, LIBERO, get_backend

    backend = get_backend(args.backend)
    suite = args.suite or ("libero-loho" if backend.name == LIBERO else "loho")
    tasks = backend.task_names(suite)  # a clear error for an unknown task before any worker starts
    first_seed = args.first_seed or RANGES[args.split].start
    if args.report_only:
        from hwm.evaluation.harness import aggregate

        if not any((args.out / "episodes").glob("*/*/*.json")):
            raise HwmError(f"--report-only: no finished episodes under {args.out / 'episodes'}")
        aggregate(args.out, methods, tasks, args.episodes, first_seed, args.split, backend.name)
        print((args.out / "table.md").read_text())
        return 0
    options = types.method_options(args.set)  # typed and range-checked (Method, SearchConfig, VlaInferenceConfig)
    from hwm.runtime.controller import builtin_only
    from hwm.runtime.methods import build_method

    for m in methods:  # fail fast (a missing component, a bad option) before any worker starts
        reason = builtin_only(build_method(m, args.checkpoints, **options))
        if backend.name != BUILTIN and reason:  # e.g. oracle-plan-goal, or any row with --set retry_after=N
            raise HwmError(f"--backend {backend.name}: {m} needs the built-in simulator ({reason})")
    backend.require()  # one line with the install command when the LIBERO extra is missing
    cfg = BenchmarkConfig(methods, tasks, args.episodes, first_seed,
                          args.workers, args.videos, args.checkpoints, options, split=args.split,
                          backend=backend.name)
    results = run_benchmark(cfg, args.out, force_new=args.force_new)
    print((args.out / "table.md").read_text())
    print(f"results: {args.out / 'results.json'}, chart: {args.out / 'chart.png'}")
    return 0 if results["methods"] else 1
