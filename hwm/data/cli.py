"""``hwm data ...``: datasets and traces."""

from __future__ import annotations

import argparse
from pathlib import Path

from hwm import seeds


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("data", help="generate, annotate and inspect datasets and CoT traces",
                       description="Datasets for training the H-WM components.")
    dsub = p.add_subparsers(dest="data_command", metavar="DATA_COMMAND", required=True)
    t = dsub.add_parser(
        "traces", help="chain-of-thought traces for the logical world model",
        description="Write search/judge/plan trace records (JSON lines) from random problems and "
        "the short task suite. See hwm/data/traces.py for the format. Resumable.",
    )
    t.add_argument("--out", type=Path, default=Path("runs/traces/train"))
    t.add_argument("--problems", type=int, default=2000, help="number of random problems")
    t.add_argument("--split", choices=("train", "valid", "eval"), default="train",
                   help="seed range to draw problems from (held-out sets: valid, eval)")
    t.add_argument("--min-steps", type=int, default=1)
    t.add_argument("--max-steps", type=int, default=20)
    t.add_argument("--negatives", type=int, default=1, help="judge negatives per plan step")
    t.add_argument("--no-short-tasks", action="store_true", help="leave out the short task suite")
    t.add_argument("--state-dropout", type=float, default=0.0,
                   help="fraction of search records whose prompt state misses 10-40%% of its atoms")
    t.add_argument("--workers", type=int, default=2)
    t.set_defaults(func=cmd_traces)


def cmd_traces(args: argparse.Namespace) -> int:
    from hwm.data.trace_gen import TraceJob, generate_traces

    job = TraceJob(
        out=str(args.out), seed_start=seeds.RANGES[args.split].start, n_problems=args.problems,
        min_steps=args.min_steps, max_steps=args.max_steps, negatives_per_step=args.negatives,
        include_short_tasks=not args.no_short_tasks and args.split == "train", state_dropout=args.state_dropout,
    )
    info = generate_traces(job, workers=args.workers)
    print(f"wrote {info['records']} records in {len(info['files'])} files to {args.out}")
    return 0
