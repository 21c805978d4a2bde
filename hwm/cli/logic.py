"""Commands of the symbolic layer: ``hwm tasks``, ``hwm plan``, ``hwm check``, ``hwm random``."""

from __future__ import annotations

import argparse

from rich.console import Console
from rich.table import Table

from hwm.cli import args as types
from hwm.cli.args import THREADS_HELP, default_threads
from hwm.logic.codec import format_action, format_state, parse_plan
from hwm.logic.metrics import q_score
from hwm.logic.pddl_io import problem_to_pddl
from hwm.logic.planner import HEURISTICS, METHODS, plan
from hwm.logic.validate import check_plan
from hwm.tasks import TaskSpec


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tasks", help="list the tasks (built-in, and LIBERO's with its extra)",
                       description="List the tasks with their simulator backend, scene, plan length and "
                       "instruction: the built-in simulator's, and the LIBERO backend's (libero-loho) when its "
                       "optional extra is installed (`make setup-libero`).")
    p.add_argument("--suite", help="only this suite (loho, short, libero-loho)")
    p.set_defaults(func=cmd_tasks)

    p = sub.add_parser(
        "plan", help="plan a task with the classical planner",
        description="Plan a task (built-in name like loho/t1, or a task YAML path) and print the "
        "plan with the logical state after each step. A* with LM-cut returns optimal plans.",
    )
    p.add_argument("--task", required=True, help="task name (see `hwm tasks`) or YAML path")
    p.add_argument("--method", choices=METHODS, default="astar", help="search (default: astar)")
    p.add_argument("--heuristic", choices=HEURISTICS, default="lmcut",
                   help="heuristic for astar/gbfs (default: lmcut)")
    p.add_argument("--pddl", type=types.output_file, help="also write the problem as a PDDL file here")
    p.add_argument("--quiet", action="store_true", help="print only the plan")
    p.add_argument("--model", type=types.input_dir, default=None,
                   help="plan with a trained logical world model (folder) instead of the classical planner")
    p.add_argument("--threads", type=types.positive_int, default=default_threads(),
                   help="with --model: " + THREADS_HELP)
    p.add_argument("--greedy", action="store_true", help="with --model: greedy decoding, no search")
    p.add_argument("--verifier", action="store_true", help="with --model: symbolic verifier in the loop")
    p.add_argument("--strategy", choices=["beam", "best-first"], default=None,
                   help="with --model: beam search, or best-first tree search (default: SearchConfig's)")
    p.add_argument("--drop", type=types.fraction, default=0.0,
                   help="remove this fraction of the initial atoms, in [0, 1] (robustness to incomplete labels)")
    p.add_argument("--seed", type=types.seed, default=0, help="sampling seed (with --model) and --drop seed")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser(
        "check", help="check a text plan against a task",
        description="Check a plan written in the canonical text form, e.g. "
        "'(pick butter_1 table) (put-in butter_1 drawer_1)'; says which step and atom fail.",
    )
    p.add_argument("--task", required=True, help="task name or YAML path")
    p.add_argument("--plan", required=True, type=types.plan_text,
                   help="the plan text, or @FILE to read it from a file (UTF-8)")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser(
        "random", help="generate a random problem (1-20 steps)",
        description="Generate a random tabletop problem with an optimal plan; deterministic per seed.",
    )
    p.add_argument("--seed", type=types.seed, default=0, help="problem seed (default 0)")
    p.add_argument("--min-steps", type=types.plan_steps, default=1, help="shortest plan, 1-20 (default 1)")
    p.add_argument("--max-steps", type=types.plan_steps, default=20, help="longest plan, 1-20 (default 20)")
    p.add_check(types.ordered("--min-steps", "--max-steps"))
    p.set_defaults(func=cmd_random)


def cmd_tasks(args: argparse.Namespace) -> int:
    from hwm.sim.libero.suite import INSTALL_HINT, libero_available, list_libero_tasks, load_libero_task
    from hwm.tasks import list_tasks, load_task

    table = Table(title="hwm tasks")
    for col in ("task", "backend", "scene", "steps", "instruction"):
        table.add_column(col)
    rows = [(name, "builtin", load_task(name)) for name in list_tasks(args.suite)]
    libero = list_libero_tasks(args.suite)  # the task files ship with hwm; running them needs the extra
    if libero_available():
        rows += [(name, "libero", load_libero_task(name).spec) for name in libero]
    if not rows and not libero:
        from hwm.errors import TaskError

        raise TaskError(f"no tasks in suite {args.suite!r}")
    for name, backend, t in rows:
        table.add_row(name, backend, t.scene, str(t.plan_length or "?"), t.instruction)
    console = Console()
    if rows:
        console.print(table)
    if libero and not libero_available():
        suites: dict[str, list[str]] = {}
        for name in libero:
            suites.setdefault(name.partition("/")[0], []).append(name)
        listed = ", ".join(f"{n[0]} ... {n[-1].rpartition('/')[2]}" if len(n) > 1 else n[0] for n in suites.values())
        console.print(f"the LIBERO tasks {listed} (backend libero) are not listed: they need the optional LIBERO "
                      f"extra; run `{INSTALL_HINT}", markup=False, highlight=False, soft_wrap=True)
    return 0


def _print_plan(console: Console, init, actions, states, quiet: bool) -> None:
    if not quiet:
        console.print(f"[bold]X0[/bold] {format_state(init)}")
    for i, (a, s) in enumerate(zip(actions, states[1:], strict=True), 1):
        console.print(f"[bold cyan]{i:>2}[/bold cyan] {format_action(a)}")
        if not quiet:
            console.print(f"   [dim]X{i}[/dim] {format_state(s)}")


def symbolic_task(name: str) -> TaskSpec:
    """A built-in task, a task file or a LIBERO task (its symbolic problem needs no LIBERO install)."""
    from hwm.sim.libero.suite import list_libero_tasks, load_libero_task
    from hwm.tasks import load_task

    if name in list_libero_tasks():
        return load_libero_task(name).spec
    return load_task(name)


def cmd_plan(args: argparse.Namespace) -> int:
    spec = symbolic_task(args.task)
    problem = spec.problem()
    console = Console(highlight=False, soft_wrap=True)
    if args.pddl:
        args.pddl.write_text(problem_to_pddl(problem))
    init = problem.init
    if args.drop:
        from hwm.evaluation.lwm import drop_atoms

        init = drop_atoms(problem.init, args.drop, args.seed)
        console.print(f"removed {len(problem.init) - len(init)} of {len(problem.init)} initial atoms: "
                      f"{format_state(problem.init - init)}")
    if args.model:
        return _plan_with_model(args, spec, problem, init, console)
    result = plan(problem, method=args.method, heuristic=args.heuristic, init=init)
    console.print(f"[bold]{spec.name}[/bold]: {spec.instruction}")
    console.print(f"goal: {format_state(spec.goal)}")
    _print_plan(console, problem.init, result.actions, result.states, args.quiet)
    check = check_plan(problem, result.actions)
    tag = "optimal" if result.optimal else "not proven optimal"
    console.print(
        f"{len(result)} steps ({tag}), {result.expansions} expansions, "
        f"{result.seconds * 1000:.1f} ms; symbolic check: {'valid' if check.ok else check.message}"
    )
    return 0 if check.ok else 1


def cmd_check(args: argparse.Namespace) -> int:
    spec = symbolic_task(args.task)
    problem = spec.problem()
    text = types.plan_source(args.plan)
    actions = parse_plan(text, problem)
    result = check_plan(problem, actions)
    console = Console(highlight=False, soft_wrap=True)
    _print_plan(console, problem.init, actions[: len(result.states) - 1], result.states, False)
    if spec.reference_plan:
        q = q_score(result.states, spec.reference_actions(problem))
        console.print(f"Q-Score against the reference plan: {q.score:.3f}")
    if result.ok:
        console.print("[green]valid: the plan reaches the goal[/green]")
        return 0
    console.print(f"[red]invalid: {result.message}[/red]")
    return 1


def cmd_random(args: argparse.Namespace) -> int:
    from hwm.tasks import random_problem

    g = random_problem(args.seed, args.min_steps, args.max_steps)
    console = Console(highlight=False, soft_wrap=True)
    console.print(f"[bold]{g.spec.name}[/bold]: {g.spec.instruction}")
    console.print("objects: " + ", ".join(f"{o} - {t}" for o, t in sorted(g.spec.objects.items())))
    console.print(f"goal: {format_state(g.spec.goal)}")
    _print_plan(console, g.spec.init, g.solution.actions, g.solution.states, False)
    console.print(f"{len(g.solution)} steps ({'optimal' if g.solution.optimal else 'near-optimal'})")
    return 0


def _plan_with_model(args, spec, problem, init, console: Console) -> int:
    import torch

    from hwm.models.lwm.modeling_lwm import LogicalWorldModel
    from hwm.models.lwm.search_lwm import SearchConfig, plan_with_lwm

    torch.set_num_threads(args.threads)
    model = LogicalWorldModel.load(args.model)
    cfg = SearchConfig.greedy() if args.greedy else SearchConfig(verifier=args.verifier, seed=args.seed)
    if args.strategy and not args.greedy:
        cfg.strategy = args.strategy
    result = plan_with_lwm(model, problem, init=init, cfg=cfg)
    console.print(f"[bold]{spec.name}[/bold]: {spec.instruction}")
    console.print(f"goal: {format_state(spec.goal)}")
    console.print(f"[bold]X0[/bold] {format_state(init)}")
    for i, (a, s, j) in enumerate(zip(result.actions, result.states[1:], result.judgements, strict=True), 1):
        scores = ", ".join(f"{k} {v}" for k, v in j.items())
        console.print(f"[bold cyan]{i:>2}[/bold cyan] {format_action(a)}   [dim]judge: {scores}[/dim]")
        console.print(f"   [dim]X{i} (predicted)[/dim] {format_state(s)}")
    check = check_plan(problem, result.actions)
    console.print(
        f"{len(result.actions)} steps in {result.seconds:.2f} s ({result.proposals} proposals, "
        f"{result.rejected} rejected{f', {result.restarts} restarts' if result.restarts else ''}); "
        f"the model {'reached' if result.reached_goal else 'did not reach'} the goal"
        f"{'' if result.reached_goal else ' (' + result.reason + ')'}"
    )
    console.print("symbolic layer: " + ("[green]valid, reaches the goal[/green]" if check.ok
                                        else f"[red]rejects it: {check.message}[/red]"))
    return 0 if check.ok else 1
