"""Simulator speed: control steps/s with 0, 1 and 2 cameras (128 px), and reset time.

One process, one after another, on ``loho/t5`` (the cabinet scene, the largest) with a fixed
sequence of random actions; LP_NUM_THREADS=1 so software GL uses one core. The expert's own
overhead is excluded (see benchmarks/expert_success.py for whole episodes).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("LP_NUM_THREADS", "1")

TASK = "loho/t5"
SIZE = 128


def _steps_per_s(cameras: tuple[str, ...], n: int) -> float:
    import numpy as np

    import hwm.sim  # noqa: F401
    from hwm.sim.env import TabletopEnv

    env = TabletopEnv(TASK, image_size=SIZE, cameras=cameras)
    env.reset(seed=2_000_000)
    actions = np.random.default_rng(0).uniform(-1, 1, (n, 5)).astype(np.float32)
    for a in actions[:10]:  # warm up (GL context, caches)
        env.step(a)
    t0 = time.perf_counter()
    for i, a in enumerate(actions):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc or i % 200 == 199:
            env.reset(seed=2_000_000 + i)  # keep the gripper in a busy, cluttered scene
    dt = time.perf_counter() - t0
    env.close()
    # Resets inside the loop cost a little; they are < 1% of the time at 200 steps each.
    return n / dt


def _reset_ms(n: int) -> float:
    import hwm.sim  # noqa: F401
    from hwm.sim.env import TabletopEnv

    env = TabletopEnv(TASK, image_size=SIZE, cameras=())
    env.reset(seed=2_000_000)
    t0 = time.perf_counter()
    for i in range(n):
        env.reset(seed=2_000_001 + i)
    return (time.perf_counter() - t0) / n * 1000


def rows(quick: bool = False) -> list[dict]:
    n = 300 if quick else 2000
    none = _steps_per_s((), n)
    one = _steps_per_s(("agentview",), n)
    two = _steps_per_s(("agentview", "wrist"), n)
    reset = _reset_ms(20 if quick else 100)
    note = f"{TASK}, {SIZE} px, 20 Hz x 25 substeps, one process"
    return [
        {"name": "steps/s, no camera", "value": none, "unit": "steps/s", "note": note},
        {"name": "steps/s, 1 camera", "value": one, "unit": "steps/s",
         "note": f"ratio to no camera {one / none:.2f}"},
        {"name": "steps/s, 2 cameras", "value": two, "unit": "steps/s",
         "note": f"ratio to no camera {two / none:.2f}; bar >= 150"},
        {"name": "reset time", "value": reset, "unit": "ms",
         "note": "layout sampling + settling, no camera"},
    ]


if __name__ == "__main__":
    for r in rows():
        print(r)
