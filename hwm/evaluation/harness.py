"""The benchmark harness: methods × suites × held-out episodes, in parallel, resumable.

Each finished episode is one JSON file under ``out/episodes/<method>/<task>/<seed>.json`` (written
atomically), so an interrupted run resumes where it stopped and a rerun with the same seeds gives the
same numbers. Aggregation writes ``results.json``, ``table.md`` (the paper's Table 1 format) and
``chart.png``.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hwm.errors import HwmError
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

    @property
    def path(self) -> Path:
        return episode_path(Path(self.out), self.method, self.task, self.seed)


def episode_path(out: Path, method: str, task: str, seed: int) -> Path:
    return out / "episodes" / method / task.replace("/", "_") / f"{seed}.json"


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

    def jobs(self, out: Path) -> list[EpisodeJob]:
        if self.split not in ("eval", "valid"):
            raise HwmError(f"split must be 'eval' or 'valid', got {self.split!r}")
        r = RANGES[self.split]
        if self.first_seed not in r or self.first_seed + self.episodes - 1 not in r:
            raise HwmError(f"{self.split} seeds must lie in [{r.start}, {r.stop}), got {self.first_seed}..."
                           f"{self.first_seed + self.episodes - 1}")
        return [EpisodeJob(m, t, self.first_seed + i, str(out), self.checkpoints, video=i < self.videos,
                           options=tuple(sorted(self.options.items())))
                for m in self.methods for t in self.tasks for i in range(self.episodes)]


# ----------------------------------------------------------------------------- worker side
_CACHE: dict[tuple, Any] = {}


def _worker_init() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    torch.set_num_threads(1)  # one process per core


def run_job(job: EpisodeJob) -> dict[str, Any]:
    """Run one episode (in a worker process) and write its JSON; returns the result dict."""
    import gymnasium as gym

    import hwm.sim  # noqa: F401  (registers the env)
    from hwm.runtime.controller import run_episode
    from hwm.runtime.methods import build_method

    key = (job.method, job.checkpoints, job.options)
    if key not in _CACHE:
        _CACHE[key] = build_method(job.method, job.checkpoints, **dict(job.options))
    method = _CACHE[key]
    env_key = ("env", job.task)
    if env_key not in _CACHE:
        _CACHE[env_key] = gym.make("hwm/Tabletop-v0", task=job.task, image_size=128)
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
    job.path.parent.mkdir(parents=True, exist_ok=True)
    tmp = job.path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(job.path)
    return data


# ----------------------------------------------------------------------------- driver side
def run_benchmark(cfg: BenchmarkConfig, out: str | Path) -> dict[str, Any]:
    from hwm.parallel import parallel_map

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = cfg.jobs(out)
    todo = [j for j in jobs if not j.path.is_file()]
    if len(todo) < len(jobs):
        log.info("resuming: %d of %d episodes already done in %s", len(jobs) - len(todo), len(jobs), out)
    # Interleave methods and tasks so a partial run already covers every row.
    todo.sort(key=lambda j: (j.seed, j.task, j.method))
    for _ in parallel_map(run_job, todo, workers=cfg.workers, desc="episodes", initializer=_worker_init):
        pass
    return aggregate(out, cfg.methods, cfg.tasks, cfg.episodes, cfg.first_seed, cfg.split)


def aggregate(out: Path, methods: list[str], tasks: list[str], episodes: int, first_seed: int,
              split: str = "eval") -> dict[str, Any]:
    from hwm.evaluation.report import (
        first_failures,
        forget_traces,
        grasp_endings,
        place_endings,
        retry_outcomes,
        subtask_outcomes,
        write_chart,
        write_first_failure_table,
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
    for m in methods:
        per_task = {}
        traces = []
        for t in tasks:
            eps = []
            for i in range(episodes):
                p = episode_path(out, m, t, first_seed + i)
                if p.is_file():
                    eps.append(json.loads(p.read_text()))
                    if p.with_suffix(".jsonl").is_file():
                        traces.append(p.with_suffix(".jsonl"))
            if not eps:
                continue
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
                       "q_score": sum(v["q_score"] for v in per_task.values()) / n}
            subtasks[m] = subtask_outcomes(traces)
            failures[m] = first_failures(traces)
            grasps[m] = grasp_endings(traces)
            places[m] = place_endings(traces)
            retries[m] = retry_outcomes(traces)
            forget_traces()
    results = {"methods": rows, "tasks": tasks, "episodes": episodes, "first_seed": first_seed, "split": split,
               "subtasks": subtasks, "first_failures": failures, "grasp_endings": grasps,
               "place_endings": places, "retries": retries}
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "table.md").write_text(write_table(results))
    (out / "subtasks.md").write_text(write_subtask_table(subtasks) + "\n" + write_first_failure_table(failures)
                                     + ("\n" + write_grasp_ending_table(grasps) if any(grasps.values()) else "")
                                     + ("\n" + write_place_ending_table(places) if any(places.values()) else "")
                                     + ("\n" + write_retry_table(retries) if any(retries.values()) else ""))
    if rows:
        write_chart(results, out / "chart.png")
    return results
