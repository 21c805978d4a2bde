"""The benchmark harness: methods × suites × held-out episodes, in parallel, resumable.

Each finished episode is one JSON file under ``out/episodes/<method>/<task>/<seed>.json`` (written
atomically), so an interrupted run resumes where it stopped and a rerun with the same seeds gives the
same numbers; an episode file that cannot be read (cut short by a crash of an older version, edited) is
run again, with a warning. ``out/run.json`` (:mod:`hwm.provenance`) records the options and checkpoints the
episodes were made with: a rerun with other ``--set`` options or other checkpoint files is refused, so one
table never mixes them. Aggregation writes ``results.json``, ``table.md`` (the paper's Table 1 format),
``subtasks.md`` and ``chart.png``, each atomically.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hwm.errors import HwmError
from hwm.fileio import atomic_path, atomic_write_json, atomic_write_text
from hwm.provenance import checkpoint_hashes, start_run
from hwm.seeds import EVAL, RANGES

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeJob:
    method: str
    task: str
    seed: int
    out: str
    checkpoints: str
    video: bool = False
    trace: bool = True
    options: tuple[tuple[str, Any], ...] = ()
    backend: str = "builtin"  # hwm.sim.backends: builtin or libero

    @property
    def path(self) -> Path:
        return episode_path(Path(self.out), self.method, self.task, self.seed)


def episode_path(out: Path, method: str, task: str, seed: int) -> Path:
    return out / "episodes" / method / task.replace("/", "_") / f"{seed}.json"


EPISODE_KEYS = ("success", "q_score", "state_exact", "plan_ok", "seconds", "control_steps")


def read_episode(path: Path) -> dict[str, Any] | None:
    """An episode file's result, or None (with a warning) for one that is missing, cut short or malformed:
    such a file is no finished episode, so the benchmark runs it again and the table leaves it out."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        log.warning("%s: unreadable episode file (%s): it counts as not done and runs again", path,
                    type(err).__name__)
        return None
    missing = [k for k in EPISODE_KEYS if not isinstance(data, dict) or k not in data]
    if missing:
        log.warning("%s: not an episode result (no %s): it counts as not done and runs again", path,
                    ", ".join(missing))
        return None
    return data


@dataclass
class BenchmarkConfig:
    methods: list[str]
    tasks: list[str]
    episodes: int = 20
    first_seed: int = EVAL.start
    workers: int = 2
    videos: int = 1  # episodes per (method, task) with a video
    checkpoints: str = "checkpoints/tiny"
    options: dict[str, Any] = field(default_factory=dict)
    # "eval" for reported figures; "valid" to choose runtime options without looking at EVAL layouts
    split: str = "eval"
    backend: str = "builtin"  # the simulator (hwm.sim.backends): builtin or libero

    def jobs(self, out: Path) -> list[EpisodeJob]:
        if self.split not in ("eval", "valid"):
            raise HwmError(f"split must be 'eval' or 'valid', got {self.split!r}")
        r = RANGES[self.split]
        if self.first_seed not in r or self.first_seed + self.episodes - 1 not in r:
            raise HwmError(f"{self.split} seeds must lie in [{r.start}, {r.stop}), got {self.first_seed}..."
                           f"{self.first_seed + self.episodes - 1}")
        return [EpisodeJob(m, t, self.first_seed + i, str(out), self.checkpoints, video=i < self.videos,
                           options=tuple(sorted(self.options.items())), backend=self.backend)
                for m in self.methods for t in self.tasks for i in range(self.episodes)]


# ----------------------------------------------------------------------------- worker side
_CACHE: dict[tuple, Any] = {}


def _worker_init() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)  # one process per core


def run_job(job: EpisodeJob) -> dict[str, Any]:
    """Run one episode (in a worker process) and write its JSON; returns the result dict."""
    from hwm.runtime.controller import reads_images, run_episode
    from hwm.runtime.methods import build_method
    from hwm.sim.backends import CAMERAS, get_backend

    key = (job.method, job.checkpoints, job.options)
    if key not in _CACHE:
        _CACHE[key] = build_method(job.method, job.checkpoints, **dict(job.options))
    method = _CACHE[key]
    # At the backend's image size (128 px built-in, 256 px in LIBERO, as its datasets); no camera at all for a
    # method that reads none (the expert row) unless the episode records a video: rendering is most of its time.
    cameras = CAMERAS if job.video or reads_images(method) else ()
    env_key = ("env", job.backend, job.task, cameras)
    if env_key not in _CACHE:
        _CACHE[env_key] = get_backend(job.backend).make_env(job.task, cameras=cameras)
    env = _CACHE[env_key]
    base = job.path.with_suffix("")
    writer = None
    on_frame = None
    if job.video:
        from hwm.sim.video import VideoWriter

        writer = VideoWriter(base.with_suffix(".mp4"), fps=20)

        def on_frame(obs: dict, text: str) -> None:
            writer.add([obs["observation.images.agentview"], obs["observation.images.wrist"]], text)
    try:
        result = run_episode(env, method, job.seed, trace=base.with_suffix(".jsonl") if job.trace else None,
                             on_frame=on_frame)
    finally:
        if writer is not None:
            writer.close()
    data = result.to_json()
    atomic_write_json(job.path, data)  # written last: the file exists only for a finished episode
    return data


# ----------------------------------------------------------------------------- driver side
# What a benchmark folder holds; --force-new moves these aside (hwm.provenance.start_run).
RESULT_FILES = ("episodes", "results.json", "table.md", "subtasks.md", "chart.png")


def start_benchmark_run(cfg: BenchmarkConfig, out: Path, force_new: bool = False) -> Path | None:
    """Check ``out/run.json`` against this run and (re)write it; see :mod:`hwm.provenance`.

    Compared: the ``--set`` options (they change every episode) and the checkpoint files (their sha256). Only
    recorded: the methods, tasks, episodes, first seed and split (they choose *which* episode files exist, and
    each file is one (method, task, seed), so adding methods or episodes to a folder mixes nothing), the
    checkpoints path (the same files elsewhere are the same checkpoints), workers (every episode runs in one
    single-threaded process whatever their number) and videos (recording frames does not change the
    simulation; an episode resumed without a video just has none)."""
    options = {f"--set {k}": v for k, v in sorted(cfg.options.items())}
    recorded = {"--methods": cfg.methods, "--tasks": cfg.tasks, "--episodes": cfg.episodes,
                "--first-seed": cfg.first_seed, "--split": cfg.split, "--workers": cfg.workers,
                "--videos": cfg.videos, "--checkpoints": str(cfg.checkpoints), "--backend": cfg.backend}
    return start_run(out, "hwm benchmark", options, {"--checkpoints": checkpoint_hashes(cfg.checkpoints)},
                     recorded, RESULT_FILES, force_new=force_new)


def run_benchmark(cfg: BenchmarkConfig, out: str | Path, force_new: bool = False) -> dict[str, Any]:
    """Run the episodes not yet in ``out`` and aggregate. ``force_new``: start afresh, moving the old results
    to ``out/replaced-TIME/`` (otherwise a folder made with other options is refused)."""
    from hwm.parallel import parallel_map

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = cfg.jobs(out)
    start_benchmark_run(cfg, out, force_new)
    todo = [j for j in jobs if read_episode(j.path) is None]
    if len(todo) < len(jobs):
        log.info("resuming: %d of %d episodes already done in %s", len(jobs) - len(todo), len(jobs), out)
    # Interleave methods and tasks so a partial run already covers every row.
    todo.sort(key=lambda j: (j.seed, j.task, j.method))
    for _ in parallel_map(run_job, todo, workers=cfg.workers, desc="episodes", initializer=_worker_init):
        pass
    return aggregate(out, cfg.methods, cfg.tasks, cfg.episodes, cfg.first_seed, cfg.split, cfg.backend)


def average_se(per_task: list[list[float]]) -> float:
    """Standard error of the average over tasks of per-task means: sqrt(sum_t s_t^2 / n_t) / T, with s_t the
    sample standard deviation of task t's episodes (a task with one episode adds nothing)."""
    import math

    def var(xs: list[float]) -> float:
        if len(xs) < 2:
            return 0.0
        mean = sum(xs) / len(xs)
        return sum((x - mean) ** 2 for x in xs) / (len(xs) - 1)

    return math.sqrt(sum(var(xs) / len(xs) for xs in per_task)) / len(per_task)


def _reference_first_action(task: str, backend: str = "builtin") -> str | None:
    """The first action of a task's reference plan, as the runtime's traces write actions (None: no plan, or a
    task this install cannot load)."""
    from hwm.errors import HwmError
    from hwm.logic.codec import format_action
    from hwm.sim.backends import get_backend

    try:
        spec = get_backend(backend).load_task(task)
    except HwmError:
        return None
    return format_action(spec.reference_plan[0]) if spec.reference_plan else None


def aggregate(out: Path, methods: list[str], tasks: list[str], episodes: int, first_seed: int,
              split: str = "eval", backend: str = "builtin") -> dict[str, Any]:
    from hwm.evaluation.report import (
        first_failures,
        first_subtask_by_order,
        forget_traces,
        grasp_endings,
        place_endings,
        retry_outcomes,
        subtask_outcomes,
        write_chart,
        write_first_failure_table,
        write_first_subtask_order_table,
        write_grasp_ending_table,
        write_place_ending_table,
        write_retry_table,
        write_subtask_table,
        write_table,
    )

    rows: dict[str, Any] = {}
    subtasks: dict[str, Any] = {}
    failures: dict[str, dict[str, int]] = {}
    grasps: dict[str, dict[str, int]] = {}
    places: dict[str, dict[str, int]] = {}
    retries: dict[str, dict[str, int]] = {}
    orders: dict[str, dict[str, dict[str, int]]] = {}
    reference = {t: _reference_first_action(t, backend) for t in tasks}
    for m in methods:
        per_task = {}
        values: dict[str, dict[str, list[float]]] = {}  # per task, each episode's success and Q-Score
        traces = []
        ordered = []  # (trace, its task's reference first action)
        for t in tasks:
            eps = []
            for i in range(episodes):
                p = episode_path(out, m, t, first_seed + i)
                e = read_episode(p)
                if e is not None:
                    eps.append(e)
                    if p.with_suffix(".jsonl").is_file():
                        traces.append(p.with_suffix(".jsonl"))
                        ordered.append((traces[-1], reference[t]))
            if not eps:
                continue
            values[t] = {"success": [float(e["success"]) for e in eps], "q_score": [e["q_score"] for e in eps]}
            per_task[t] = {
                "episodes": len(eps),
                "success": sum(e["success"] for e in eps) / len(eps),
                "q_score": sum(e["q_score"] for e in eps) / len(eps),
                "state_exact": sum(e["state_exact"] for e in eps) / len(eps),
                "plan_ok": sum(e["plan_ok"] for e in eps) / len(eps),
                "mean_seconds": sum(e["seconds"] for e in eps) / len(eps),
                "mean_control_steps": sum(e["control_steps"] for e in eps) / len(eps),
            }
        if per_task:
            n = len(per_task)
            rows[m] = {"tasks": per_task,
                       "success": sum(v["success"] for v in per_task.values()) / n,
                       "q_score": sum(v["q_score"] for v in per_task.values()) / n,
                       "success_se": average_se([values[t]["success"] for t in per_task]),
                       "q_score_se": average_se([values[t]["q_score"] for t in per_task])}
            subtasks[m] = subtask_outcomes(traces)
            failures[m] = first_failures(traces)
            grasps[m] = grasp_endings(traces)
            places[m] = place_endings(traces)
            retries[m] = retry_outcomes(traces)
            orders[m] = first_subtask_by_order(ordered)
            forget_traces()
    results = {"methods": rows, "tasks": tasks, "episodes": episodes, "first_seed": first_seed, "split": split,
               "subtasks": subtasks, "first_failures": failures, "grasp_endings": grasps,
               "place_endings": places, "retries": retries, "first_subtask_by_order": orders}
    atomic_write_json(out / "results.json", results)
    atomic_write_text(out / "table.md", write_table(results))
    atomic_write_text(out / "subtasks.md", write_subtask_table(subtasks) + "\n" + write_first_failure_table(failures)
                      + ("\n" + write_grasp_ending_table(grasps) if any(grasps.values()) else "")
                      + ("\n" + write_place_ending_table(places) if any(places.values()) else "")
                      + ("\n" + write_retry_table(retries) if any(retries.values()) else "")
                      + ("\n" + write_first_subtask_order_table(orders) if any(orders.values()) else ""))
    if rows:
        with atomic_path(out / "chart.png") as tmp:  # savefig picks the format from the suffix: kept
            write_chart(results, tmp)
    return results
