"""Generate trace files: random problems (train or held-out seeds) and the short task suite.

Output is a folder of JSON-lines shards (``shard-00000.jsonl`` …) plus ``manifest.json``; a killed
run resumes by skipping finished shards (each shard is written atomically).
"""

from __future__ import annotations

import json
import random
import zlib
from dataclasses import dataclass
from pathlib import Path

from hwm.data.traces import TraceRecord, traces_for_plan, write_jsonl
from hwm.errors import HwmError
from hwm.fileio import atomic_write_json
from hwm.parallel import parallel_map
from hwm.provenance import code_version, differences
from hwm.tasks import benchmark_goals, list_tasks, load_task, random_problem


@dataclass(frozen=True)
class TraceJob:
    out: str
    seed_start: int
    n_problems: int
    min_steps: int = 1
    max_steps: int = 20
    shard_size: int = 250
    negatives_per_step: int = 3
    include_short_tasks: bool = True
    state_dropout: float = 0.0
    detours: float = 0.0
    tasks: tuple[str, ...] = ()  # also the reference plans of these tasks (e.g. LIBERO's, for their vocabulary)


def held_out_short_tasks() -> list[str]:
    """Every fourth short task is kept out of the traces, to test planning on unseen short tasks."""
    return list_tasks("short")[::4]


def _shard(args: tuple[TraceJob, int]) -> tuple[int, int]:
    job, index = args
    path = Path(job.out) / f"shard-{index:05d}.jsonl"
    if path.exists():
        return index, -1
    excluded = benchmark_goals()
    records: list[TraceRecord] = []
    first = job.seed_start + index * job.shard_size
    last = min(job.seed_start + job.n_problems, first + job.shard_size)
    for seed in range(first, last):
        g = random_problem(seed, job.min_steps, job.max_steps)
        if g.spec.goal in excluded:  # keep the benchmark's goals out of training
            continue
        records.extend(traces_for_plan(g.spec.problem(), g.solution.actions, random.Random(seed),
                                       job.negatives_per_step, source=f"random/{seed}",
                                       optimal=g.solution.optimal, state_dropout=job.state_dropout,
                                       detours=job.detours))
    return index, write_jsonl(records, path)


def generate_traces(job: TraceJob, workers: int = 2) -> dict:
    out = Path(job.out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / "manifest.json"
    if manifest.exists():
        try:
            old = json.loads(manifest.read_text())
        except json.JSONDecodeError as err:
            raise HwmError(f"{manifest}: malformed JSON ({err}); use another --out or delete it") from None
        now = json.loads(json.dumps(job.__dict__))  # as the manifest holds it (tuples as lists)
        if not isinstance(old, dict) or old.get("job") != now:
            was = (old.get("job") or {}) if isinstance(old, dict) else {}
            diffs = differences(was, now, str(manifest))
            raise HwmError(f"{out} holds traces made with other settings: {'; '.join(diffs)}; use another --out "
                           "or delete it")
    # The manifest is this folder's provenance: the job's settings (compared above) and the code version.
    atomic_write_json(manifest, {"job": job.__dict__, "complete": False, "code": code_version()}, indent=2)
    n_shards = (job.n_problems + job.shard_size - 1) // job.shard_size
    if job.include_short_tasks:
        short = out / "short-tasks.jsonl"
        if not short.exists():
            recs: list[TraceRecord] = []
            held_out = set(held_out_short_tasks())
            for name in (n for n in list_tasks("short") if n not in held_out):
                spec = load_task(name)
                recs.extend(traces_for_plan(spec.problem(), spec.reference_actions(),
                                            random.Random(zlib.crc32(name.encode())), job.negatives_per_step,
                                            state_dropout=job.state_dropout, detours=job.detours))
            write_jsonl(recs, short)
    if job.tasks:
        named = out / "tasks.jsonl"
        if not named.exists():
            from hwm.sim.backends import task_backend

            recs = []
            for name in job.tasks:
                spec = task_backend(name).load_task(name)
                recs.extend(traces_for_plan(spec.problem(), spec.reference_actions(),
                                            random.Random(zlib.crc32(name.encode())), job.negatives_per_step,
                                            source=name, state_dropout=job.state_dropout, detours=job.detours))
            write_jsonl(recs, named)
    for _ in parallel_map(_shard, [(job, i) for i in range(n_shards)], workers, "trace shards"):
        pass
    files = sorted(out.glob("*.jsonl"))
    count = sum(1 for f in files for _ in f.open())
    info = {"job": job.__dict__, "complete": True, "files": [f.name for f in files], "records": count,
            "code": code_version()}
    atomic_write_json(manifest, info, indent=2)
    return info
