"""``hwm demo``: the main job on the built-in default.

Until the learned components exist (runtime issue), the demo runs the best end-to-end job that
does: plan a LIBERO-LoHo task with the classical planner, then execute the plan in the built-in
MuJoCo simulator with the scripted expert, print each subtask live and write a video.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo", help="plan a LoHo task and execute it in the simulator (main job)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--task", default="loho/t1", help="task to run (default: loho/t1)")
    p.add_argument("--seed", type=int, default=2_000_000, help="layout seed (default: an EVAL seed)")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default: runs/demo)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from hwm.logic.codec import format_action, format_state
    from hwm.logic.planner import plan
    from hwm.tasks import load_task

    console = Console(highlight=False, soft_wrap=True)
    spec = load_task(args.task)
    problem = spec.problem()
    result = plan(problem)
    console.print(f"[bold]{spec.name}[/bold]: {spec.instruction}")
    console.print(f"initial state: {format_state(problem.init)}")
    console.print(f"plan ({len(result)} steps, optimal, {result.seconds * 1000:.1f} ms):")
    for i, a in enumerate(result.actions, 1):
        console.print(f"  {i}. {format_action(a)}")
    try:
        from hwm.sim.demo import execute_demo
    except ModuleNotFoundError:
        console.print("[yellow]the simulator is not available; printed the plan only[/yellow]")
        return 0
    return execute_demo(spec, list(result.actions), args.seed, args.out, console)
