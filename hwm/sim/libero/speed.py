"""Speed of the LIBERO backend on this machine: build, reset, steps with and without cameras, one predicate.

    MUJOCO_GL=egl OMP_NUM_THREADS=1 .venv-libero/bin/python -m hwm.sim.libero.speed --task libero-loho/t1

Prints a markdown table (best of ``--repeats`` where it times a loop).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from hwm.seeds import TEST


def _best(fn: Callable[[], object], repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def measure(task: str, steps: int = 40, repeats: int = 2, image_size: int = 128) -> list[tuple[str, str]]:
    """(what, figure) rows for ``task``."""
    from hwm.sim.libero.env import LiberoEnv

    rows: list[tuple[str, str]] = []
    rng = np.random.default_rng(0)
    actions = np.clip(rng.normal(0, 0.3, (steps, 7)), -1, 1)

    def rate(env: LiberoEnv) -> float:
        env.reset(seed=TEST.start)
        return steps / _best(lambda: [env.step(a) for a in actions], repeats)

    t0 = time.perf_counter()
    env = LiberoEnv(task, cameras=())
    rows.append(("build an env (no cameras)", f"{time.perf_counter() - t0:.1f} s"))
    rows.append(("reset (layout sampled, settled, checked)",
                 f"{_best(lambda: env.reset(seed=TEST.start), repeats):.2f} s"))
    rows.append(("step, no cameras", f"{rate(env):.1f} steps/s"))
    reader = env.state_reader
    rows.append(("our logical state, one read", f"{_best(reader, 20) * 1e3:.2f} ms"))
    d = env.domain
    goal = d.parsed_problem["goal_state"][0]
    rows.append(("one LIBERO predicate", f"{_best(lambda: d._eval_predicate(goal), 50) * 1e3:.3f} ms"))
    env.close()
    for rendering in ("faithful", "fast"):
        cam = LiberoEnv(task, image_size=image_size, rendering=rendering)
        rows.append((f"step, two {image_size} px cameras, {rendering} rendering", f"{rate(cam):.2f} steps/s"))
        frame = _best(lambda cam=cam: cam.render_camera("agentview"), 5)
        rows.append((f"one {image_size} px frame, {rendering}", f"{frame * 1e3:.0f} ms"))
        cam.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="libero-loho/t1")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args(argv)
    rows = measure(args.task, args.steps, args.repeats)
    print(f"\n{args.task}\n\n| what | figure |\n|---|---|")
    for what, fig in rows:
        print(f"| {what} | {fig} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
