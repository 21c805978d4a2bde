"""Hierarchical runtime: end-to-end control-loop rate in the simulator and each component's time per
subtask, for the scripted-expert method (always available) and for H-WM when ``checkpoints/tiny``
holds the trained components (or ``HWM_CHECKPOINTS`` points at a folder that does): ``hwm`` with the shipped
settings and ``hwm-fast`` (the policy's passes compiled, 5 Euler steps per chunk, one plan search;
docs/runtime.md#speed). The hwm-fast rows are left out of the quick mode (compiling takes a minute on a cold
cache)."""

from __future__ import annotations

import os
from pathlib import Path

CHECKPOINTS = Path(os.environ.get("HWM_CHECKPOINTS", "checkpoints/tiny"))


def _measure(method_name: str, episodes: int) -> list[dict]:
    import gymnasium as gym

    import hwm.sim  # noqa: F401
    from hwm.runtime.controller import run_episode
    from hwm.runtime.methods import build_method

    method = build_method(method_name, CHECKPOINTS)
    env = gym.make("hwm/Tabletop-v0", task="loho/t1", image_size=128)
    if method_name == "hwm-fast":  # compile outside the timed episodes (once per process, as a server would)
        run_episode(env, method, 1_999_999)
    steps = seconds = subtasks = 0.0
    timing: dict[str, float] = {}
    for i in range(episodes):
        r = run_episode(env, method, 2_000_000 + i)
        steps += r.control_steps
        seconds += r.seconds
        subtasks += max(1, len(r.plan))
        for k, v in r.timing.items():
            timing[k] = timing.get(k, 0.0) + v
    env.close()
    rows = [{"name": f"{method_name}: control loop (loho/t1, 2 cameras 128 px)", "value": steps / seconds,
             "unit": "steps/s", "note": f"{episodes} episode(s), {steps:.0f} steps, world models amortized; 1 process"}]
    for k, v in timing.items():
        rows.append({"name": f"{method_name}: {k} per control step", "value": 1000 * v / steps, "unit": "ms",
                     "note": f"{subtasks:.0f} subtasks"})
    return rows


def rows(quick: bool = False) -> list[dict]:
    import torch

    os.environ.setdefault("MUJOCO_GL", "egl")
    torch.set_num_threads(1)
    out = _measure("expert", 1 if quick else 3)
    if (CHECKPOINTS / "manifest.json").is_file():
        hwm = _measure("hwm", 1 if quick else 3)
        out += hwm
        out.append({"name": "hwm / expert control-loop rate", "value": hwm[0]["value"] / out[0]["value"], "unit": "x",
                    "note": "same run: the machine's speed cancels; the expert loop is the simulator's ceiling"})
        if not quick:
            fast = _measure("hwm-fast", 3)
            out += fast
            out.append({"name": "hwm-fast / expert control-loop rate", "value": fast[0]["value"] /
                        out[0]["value"], "unit": "x", "note": "same run"})
    else:
        out.append({"name": "hwm: control loop", "value": "n/a", "unit": "",
                    "note": f"no trained components in {CHECKPOINTS}"})
    return out
