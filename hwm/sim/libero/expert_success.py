"""The LIBERO expert's success per task, and whether our logical state agrees with LIBERO's ``check_success``.

One process, one env per task, episodes one after another (LIBERO is single-threaded here; run one of these at a
time)::

    MUJOCO_GL=egl OMP_NUM_THREADS=1 .venv-libero/bin/python -m hwm.sim.libero.expert_success \\
        --tasks libero-loho --seeds 20 --out runs/libero/expert.json

Seeds are EVAL seeds from 2000000 (``--first`` to move them). Prints one line per episode and a table per task:
successes, episodes where our goal check and LIBERO's disagree at the end, failures by step, control steps,
seconds.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

from hwm.seeds import EVAL, check_range
from hwm.sim.libero.suite import list_libero_tasks


def measure(task: str, seeds: list[int], echo: Any = print) -> dict[str, Any]:
    """Run the expert on ``task`` for each seed (cameras off); a JSON-able summary with every episode."""
    import gymnasium as gym

    from hwm.sim.libero.expert import run_libero_expert

    t0 = time.perf_counter()
    env = gym.make("hwm/Libero-v0", task=task, cameras=())
    build_s = time.perf_counter() - t0
    episodes = []
    for seed in seeds:
        t1 = time.perf_counter()
        r = run_libero_expert(env, seed=seed)
        ep = {"seed": seed, "success": r.success, "libero_success": r.libero_success, "agrees": r.agrees,
              "q_score": r.q_score, "steps": r.n_steps, "seconds": round(time.perf_counter() - t1, 1),
              "failed_step": None if r.failed_step is None else r.steps[r.failed_step].action,
              "attempts": [s.attempts for s in r.steps], "reason": r.reason}
        episodes.append(ep)
        echo(r.summary() + ("" if r.agrees else "  DISAGREES with LIBERO") + f"  [{ep['seconds']} s]")
    env.close()
    ok = sum(e["success"] for e in episodes)
    return {"task": task, "episodes": len(episodes), "success": ok, "agree": sum(e["agrees"] for e in episodes),
            "libero_success": sum(e["libero_success"] for e in episodes),
            "failures": dict(Counter(e["failed_step"] or "goal" for e in episodes if not e["success"])),
            "mean_steps": round(sum(e["steps"] for e in episodes) / max(1, len(episodes)), 1),
            "build_s": round(build_s, 1), "seconds": round(time.perf_counter() - t0, 1), "runs": episodes}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default="libero-loho", help="a suite (libero-loho) or comma-separated task names")
    p.add_argument("--seeds", type=int, default=20, help="episodes per task")
    p.add_argument("--first", type=int, default=EVAL.start, help="first seed (an EVAL seed)")
    p.add_argument("--out", type=Path, default=None, help="write the summary as JSON here")
    args = p.parse_args(argv)
    names = list_libero_tasks(args.tasks) or args.tasks.split(",")
    seeds = [check_range(args.first + i, "eval") for i in range(args.seeds)]
    results = []
    for name in names:
        results.append(measure(name, seeds))
    print("\n| task | success | agrees with LIBERO | LIBERO success | mean steps | failed steps | seconds |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        fails = ", ".join(f"{k} x{v}" for k, v in r["failures"].items()) or "-"
        print(f"| {r['task']} | {r['success']}/{r['episodes']} | {r['agree']}/{r['episodes']} | "
              f"{r['libero_success']}/{r['episodes']} | {r['mean_steps']} | {fails} | {r['seconds']} |")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"seeds": seeds, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
