"""The LIBERO expert's success per task, and whether our logical state agrees with LIBERO's ``check_success``.

One process, one env per task, episodes one after another (LIBERO is single-threaded here; run one of these at a
time)::

    MUJOCO_GL=egl OMP_NUM_THREADS=1 .venv-libero/bin/python -m hwm.sim.libero.expert_success \\
        --tasks libero-loho --seeds 20 --out runs/libero/expert.json

Seeds are EVAL seeds from 2000000 (``--first`` to move them). ``--init-states N`` starts instead from LIBERO's own
first N init states of each task (LIBERO-10 ships 50 per task; ``--first`` is then the first index); an init state
that does not read as the task's initial state (an object LIBERO left on the floor) is skipped and reported. Prints
one line per episode and a table per task: successes, episodes where our goal check and LIBERO's disagree at the
end, failures by step, control steps, seconds.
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


def measure(task: str, seeds: list[int], echo: Any = print, init_states: bool = False) -> dict[str, Any]:
    """Run the expert on ``task`` for each seed (cameras off); a JSON-able summary with every episode.

    ``init_states``: ``seeds`` are indices of LIBERO's init states of the task instead."""
    import gymnasium as gym

    from hwm.sim.errors import SimError
    from hwm.sim.libero.expert import LIBERO_PRIMITIVES, run_libero_expert
    from hwm.sim.libero.suite import load_libero_task

    t0 = time.perf_counter()
    steps = [a.name for a in load_libero_task(task).spec.reference_actions()]
    lacking = sorted({a for a in steps if a not in LIBERO_PRIMITIVES})
    if lacking:  # not run: the expert has no motion for these actions yet
        echo(f"{task}: not run: the expert has no primitive for {', '.join(lacking)}")
        return {"task": task, "episodes": 0, "success": 0, "agree": 0, "libero_success": 0, "failures": {},
                "mean_steps": 0.0, "build_s": 0.0, "seconds": 0.0, "runs": [], "skipped": [],
                "missing_primitives": lacking}
    env = gym.make("hwm/Libero-v0", task=task, cameras=())
    build_s = time.perf_counter() - t0
    episodes, skipped = [], []
    for seed in seeds:
        t1 = time.perf_counter()
        try:
            if init_states:
                r = run_libero_expert(env, options={"init_state_index": seed})
            else:
                r = run_libero_expert(env, seed=seed)
        except SimError as err:
            if not init_states or "reset scene reads as" not in str(err):
                raise
            skipped.append({"init_state": seed, "reason": str(err)})
            echo(f"{task} init state {seed}: skipped: {err}")
            continue
        ep = {"init_state" if init_states else "seed": seed, "success": r.success,
              "libero_success": r.libero_success, "agrees": r.agrees, "q_score": r.q_score, "steps": r.n_steps,
              "seconds": round(time.perf_counter() - t1, 1),
              "failed_step": None if r.failed_step is None else r.steps[r.failed_step].action,
              "attempts": [s.attempts for s in r.steps], "reason": r.reason}
        episodes.append(ep)
        line = r.summary().replace("seed None", f"init state {seed}") if init_states else r.summary()
        echo(line + ("" if r.agrees else "  DISAGREES with LIBERO") + f"  [{ep['seconds']} s]")
    env.close()
    ok = sum(e["success"] for e in episodes)
    return {"task": task, "episodes": len(episodes), "success": ok, "agree": sum(e["agrees"] for e in episodes),
            "libero_success": sum(e["libero_success"] for e in episodes),
            "failures": dict(Counter(e["failed_step"] or "goal" for e in episodes if not e["success"])),
            "mean_steps": round(sum(e["steps"] for e in episodes) / max(1, len(episodes)), 1),
            "build_s": round(build_s, 1), "seconds": round(time.perf_counter() - t0, 1), "runs": episodes,
            "skipped": skipped}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default="libero-loho",
                   help="a suite (libero-loho, libero-10) or comma-separated task names")
    p.add_argument("--seeds", type=int, default=20, help="episodes per task")
    p.add_argument("--init-states", type=int, default=None, metavar="N",
                   help="start from LIBERO's first N init states of each task instead of seeds")
    p.add_argument("--first", type=int, default=None,
                   help="first seed (an EVAL seed; default 2000000), or first init state with --init-states (0)")
    p.add_argument("--out", type=Path, default=None, help="write the summary as JSON here")
    args = p.parse_args(argv)
    names = list_libero_tasks(args.tasks) or args.tasks.split(",")
    if args.init_states is not None:
        seeds = list(range(args.first or 0, (args.first or 0) + args.init_states))
    else:
        first = EVAL.start if args.first is None else args.first
        seeds = [check_range(first + i, "eval") for i in range(args.seeds)]
    results = []
    for name in names:
        results.append(measure(name, seeds, init_states=args.init_states is not None))
    print("\n| task | success | agrees with LIBERO | LIBERO success | mean steps | failed steps | seconds |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        if r.get("missing_primitives"):
            print(f"| {r['task']} | not run: no primitive for {', '.join(r['missing_primitives'])} | | | | | |")
            continue
        fails = ", ".join(f"{k} x{v}" for k, v in r["failures"].items()) or "-"
        skipped = f" ({len(r['skipped'])} init states skipped)" if r["skipped"] else ""
        print(f"| {r['task']} | {r['success']}/{r['episodes']}{skipped} | {r['agree']}/{r['episodes']} | "
              f"{r['libero_success']}/{r['episodes']} | {r['mean_steps']} | {fails} | {r['seconds']} |")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        key = "init_states" if args.init_states is not None else "seeds"
        args.out.write_text(json.dumps({key: seeds, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
