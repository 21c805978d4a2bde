"""Scripted-expert success on the LoHo tasks (issue 3 bars), on EVAL seeds the tests never use.

    python benchmarks/expert_success.py --seeds 50            # all five LoHo tasks, 2 workers
    python benchmarks/expert_success.py --tasks loho/t1 --seeds 10 --workers 1

Prints a table per task (success rate, Q-Score, control steps, wall time) and per primitive
(symbolic action type: first-try and final success of its steps), and logs every failure with
its seed, failing step and reason. Cameras are off (the expert reads the simulator state).
Bars: >= 98% per task over 50 seeds and >= 99% per primitive type.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

LOHO = ("loho/t1", "loho/t2", "loho/t3", "loho/t4", "loho/t5")


def _run_task(job: tuple[str, list[int], int, str, float]) -> list[dict]:
    task, seeds, max_attempts, which_plan, missed = job
    import hwm.sim  # noqa: F401  (GL / env registration before mujoco)
    from hwm.logic.planner import plan as make_plan
    from hwm.sim.env import TabletopEnv
    from hwm.sim.expert import Imperfections, run_expert

    env = TabletopEnv(task, cameras=())
    plan = list(make_plan(env.task.problem()).actions) if which_plan == "planner" else None
    imp = Imperfections(missed_grasp=missed) if missed else None
    out = []
    for seed in seeds:
        t0 = time.perf_counter()
        try:
            r = run_expert(env, plan, seed=seed, max_attempts=max_attempts, imperfections=imp)
        except Exception as err:  # a crash is a failure of this seed, reported with its cause
            out.append({"task": task, "seed": seed, "success": False, "q": 0.0, "steps": 0,
                        "seconds": time.perf_counter() - t0, "failure": f"crash: {err!r}",
                        "prims": []})
            continue
        out.append({
            "task": task, "seed": seed, "success": r.success, "q": r.q_score, "steps": r.n_steps,
            "seconds": time.perf_counter() - t0,
            "failure": "" if r.success else r.summary(),
            "prims": [(s.primitive, s.ok, s.first_try, s.attempts) for s in r.steps],
        })
    return out


def main(argv: list[str] | None = None) -> int:
    from hwm.seeds import EVAL

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=50, help="seeds per task (default 50)")
    ap.add_argument("--start-seed", type=int, default=EVAL.start,
                    help=f"first seed (default: the EVAL range start, {EVAL.start})")
    ap.add_argument("--tasks", nargs="*", default=list(LOHO), help="tasks (default: LoHo t1-t5)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--max-attempts", type=int, default=3, help="expert attempts per step")
    ap.add_argument("--plan", choices=("reference", "planner"), default="reference",
                    help="execute the task's reference plan (default) or the planner's plan")
    ap.add_argument("--missed-grasp", type=float, default=0.0, metavar="P",
                    help="inject a missed first grasp with probability P (recovery demos)")
    args = ap.parse_args(argv)
    seeds = list(range(args.start_seed, args.start_seed + args.seeds))
    # Split each task's seeds in chunks so both workers stay busy.
    chunk = max(1, len(seeds) // 2) if args.workers > 1 else len(seeds)
    jobs = [(t, seeds[i:i + chunk], args.max_attempts, args.plan, args.missed_grasp)
            for t in args.tasks for i in range(0, len(seeds), chunk)]
    t0 = time.perf_counter()
    rows: list[dict] = []
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            for part in pool.map(_run_task, jobs):
                rows.extend(part)
    else:
        for job in jobs:
            rows.extend(_run_task(job))
    wall = time.perf_counter() - t0

    print(f"\nexpert success on {len(seeds)} EVAL seeds from {args.start_seed} "
          f"({args.plan} plans, missed-grasp {args.missed_grasp}, {args.workers} workers, "
          f"{wall:.0f} s)")
    width = max(10, *(len(t) for t in args.tasks))
    print(f"{'task':<{width}} {'success':>9} {'Q-Score':>8} {'steps':>7} {'s/episode':>10}")
    worst = 1.0
    for task in args.tasks:
        rs = [r for r in rows if r["task"] == task]
        sr = sum(r["success"] for r in rs) / len(rs)
        worst = min(worst, sr)
        print(f"{task:<{width}} {100 * sr:>8.1f}% {sum(r['q'] for r in rs) / len(rs):>8.3f} "
              f"{sum(r['steps'] for r in rs) / len(rs):>7.0f} "
              f"{sum(r['seconds'] for r in rs) / len(rs):>10.2f}")
    prim: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0, 0])  # steps, ok, first try, tries
    for r in rows:
        for name, ok, first, attempts in r["prims"]:
            p = prim[name]
            p[0] += 1
            p[1] += ok
            p[2] += first
            p[3] += attempts
    print(f"\n{'primitive':<14} {'steps':>6} {'success':>9} {'1st try':>9} {'attempts':>9}")
    worst_p = 1.0
    for name in sorted(prim):
        n, ok, first, tries = prim[name]
        worst_p = min(worst_p, ok / n)
        print(f"{name:<14} {n:>6} {100 * ok / n:>8.1f}% {100 * first / n:>8.1f}% {tries / n:>9.2f}")
    failures = [r for r in rows if not r["success"]]
    if failures:
        print(f"\n{len(failures)} failures:")
        for r in failures:
            print("  " + r["failure"])
    ok = worst >= 0.98 and worst_p >= 0.99
    print(f"\nbars (>= 98% per task, >= 99% per primitive): {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
