"""Where one H-WM control step's time goes: a profile of a whole loho/t1 episode with the shipped checkpoints.

Each part of the loop is timed by wrapping the function that does it (rendering each camera, the policy's
input preparation, the VLA prefix, the Euler steps, the completion-head queries, the state estimator, the
visual world model's query, the logical world model's proposals and judge, and the physics), and reported
as milliseconds per control step (the world models' once-per-task and once-per-subtask costs are divided
over the episode's steps: amortized, as in the runtime). ``rest`` is what no wrapper covered (the
controller's own bookkeeping, the policy's action queue, the predicate classifiers).

    python benchmarks/run.py profile              # 1 and 2 threads, with a chart in runs/bench/profile.png

A third profile runs the ``hwm-fast`` settings (compiled policy, 5 Euler steps, one plan search) with 1 thread,
after one unprofiled episode that compiles the policy (left out of the quick mode).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

CHECKPOINTS = Path(os.environ.get("HWM_CHECKPOINTS", "checkpoints/tiny"))
CHART = Path("runs/bench/profile.png")
# (label, module, attribute) of each timed function; nested ones are subtracted from their callers.
TIMED = (
    ("render {camera}", "hwm.sim.env", "TabletopEnv.render_camera"),
    ("policy inputs", "hwm.models.vla.policy_vla", "VlaPolicy._batch"),
    ("VLA prefix", "hwm.models.vla.modeling_vla", "GuidedVLA.encode_prefix"),
    ("VLA Euler steps", "hwm.models.vla.modeling_vla", "GuidedVLA.velocity_cached"),
    ("completion head", "hwm.models.vla.modeling_vla", "GuidedVLA.completion_logit"),
    ("state estimator", "hwm.models.state.modeling_state", "StateEstimator.estimate"),
    ("VWM query", "hwm.models.vwm.modeling_vwm", "VisualWorldModel.query"),
    ("LWM proposals", "hwm.models.lwm.modeling_lwm", "LogicalWorldModel.generate"),
    ("LWM judge", "hwm.models.lwm.modeling_lwm", "LogicalWorldModel.judge"),
    ("physics", "mujoco", "mj_step"),
)


@contextlib.contextmanager
def _timers(totals: dict[str, float]) -> Iterator[None]:
    """Wrap every TIMED function; time spent in a timed callee is not counted again in its timed caller."""
    import importlib

    stack: list[float] = []  # per active timed call: time its timed callees took
    patched = []

    def wrap(label: str, fn):
        def timed(*args, **kwargs):
            stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent = time.perf_counter() - t0
                inner = stack.pop()
                # "render {camera}": one row per camera (the method's first argument after self)
                totals[label.format(camera=args[1]) if "{" in label else label] += spent - inner
                if stack:
                    stack[-1] += spent
        return timed

    for label, module_name, attr in TIMED:
        owner = importlib.import_module(module_name)
        *path, name = attr.split(".")
        for part in path:
            owner = getattr(owner, part)
        original = getattr(owner, name)
        patched.append((owner, name, original))
        setattr(owner, name, wrap(label, original))
    try:
        yield
    finally:
        for owner, name, original in reversed(patched):
            setattr(owner, name, original)


def profile(threads: int, task: str = "loho/t1", seed: int = 2_000_000, method_name: str = "hwm"
            ) -> tuple[dict[str, float], int, float]:
    """({part: seconds}, control steps, wall seconds) of one episode of ``method_name`` (hwm, hwm-fast) with
    ``threads`` torch threads."""
    import gymnasium as gym
    import torch

    import hwm.sim  # noqa: F401
    from hwm.runtime.controller import run_episode
    from hwm.runtime.methods import build_method

    torch.set_num_threads(threads)
    method = build_method(method_name, CHECKPOINTS)
    env = gym.make("hwm/Tabletop-v0", task=task, image_size=128)
    if method_name == "hwm-fast":
        run_episode(env, method, seed + 1)  # compiles the policy's passes: once per process, not profiled
    totals: dict[str, float] = defaultdict(float)
    with _timers(totals):
        t0 = time.perf_counter()
        result = run_episode(env, method, seed)
        wall = time.perf_counter() - t0
    env.close()
    return dict(totals), result.control_steps, wall


def _order(label: str) -> tuple[int, str]:
    """TIMED's order (rendering rows, one per camera, first)."""
    keys = [t[0].split(" {")[0] for t in TIMED]
    return next((i for i, k in enumerate(keys) if label.startswith(k)), len(keys)), label


def chart(profiles: dict[str, tuple[dict[str, float], int, float]], path: Path = CHART) -> Path:
    """A stacked horizontal bar per profile: ms per control step by part (a flame-style breakdown)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [*sorted({k for totals, *_ in profiles.values() for k in totals}, key=_order), "rest"]
    fig, ax = plt.subplots(figsize=(9, 1.4 + 0.5 * len(profiles)))
    colors = plt.get_cmap("tab20").colors
    for row, (totals, steps, wall) in enumerate(profiles.values()):
        parts = {**totals, "rest": max(0.0, wall - sum(totals.values()))}
        left = 0.0
        for i, label in enumerate(labels):
            ms = 1000 * parts.get(label, 0.0) / steps
            ax.barh(row, ms, left=left, color=colors[i % len(colors)], label=label if row == 0 else None)
            if ms > 1.2:
                ax.text(left + ms / 2, row, f"{ms:.1f}", ha="center", va="center", fontsize=7)
            left += ms
    ax.set_yticks(range(len(profiles)), list(profiles))
    ax.invert_yaxis()  # the first profile on top
    ax.set_xlabel("ms per control step (world models amortized over the episode)")
    ax.legend(ncol=2, fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def rows(quick: bool = False) -> list[dict]:
    os.environ.setdefault("MUJOCO_GL", "egl")
    if not (CHECKPOINTS / "manifest.json").is_file():
        return [{"name": "profile", "value": "n/a", "unit": "", "note": f"no trained components in {CHECKPOINTS}"}]
    # (chart label, row tag, torch threads, method)
    runs = [("1 thread", "1t", 1, "hwm"), ("2 threads", "2t", 2, "hwm"),
            ("1 thread, hwm-fast", "1t hwm-fast", 1, "hwm-fast")][:1 if quick else None]
    profiles = {label: profile(threads, method_name=name) for label, _, threads, name in runs}
    out = []
    for (key, tag, *_), (totals, steps, wall) in zip(runs, profiles.values(), strict=True):
        note = f"loho/t1, {steps} steps, {key}"
        for label in sorted(totals, key=_order):
            out.append({"name": f"profile {tag}: {label}", "value": 1000 * totals[label] / steps,
                        "unit": "ms/step", "note": note})
        rest = max(0.0, wall - sum(totals.values()))
        out.append({"name": f"profile {tag}: rest", "value": 1000 * rest / steps, "unit": "ms/step",
                    "note": "controller bookkeeping, predicates, queues"})
        out.append({"name": f"profile {tag}: whole step", "value": 1000 * wall / steps, "unit": "ms/step",
                    "note": f"{steps / wall:.1f} steps/s"})
    out.append({"name": "profile chart", "value": str(chart(profiles)), "unit": "", "note": "stacked ms per step"})
    return out
