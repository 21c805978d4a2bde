"""``hwm data generate`` and ``hwm data annotate``: expert demonstrations, and replay labelling.

Generation runs the scripted expert over tasks × seeds in worker processes and stages each finished
episode (see :mod:`hwm.data.lerobot_format`); a killed run resumes where it stopped. A fraction of
episodes carry a deliberate missed grasp followed by a retry, labelled ``imperfect`` in their
metadata, so that the completion head and the policies see recovery.

Annotation replays each episode's recorded actions from its recorded layout seed in the simulator
and re-derives the logical labels with the predicate classifiers (the paper's first labelling
stage), reporting frames where recorded and re-derived labels disagree.

Both run on either simulator backend (:mod:`hwm.sim.backends`: the built-in one, or LIBERO's scenes with
``backend="libero"``); an episode records its backend, so annotation replays it in the one it came from.
"""

from __future__ import annotations

import json
import os
import random
import time
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hwm.data.lerobot_format import (
    DatasetError,
    DatasetReader,
    Episode,
    finalize,
    load_info,
    stage_episode,
    staged_episodes,
)
from hwm.errors import HwmError
from hwm.fileio import atomic_path, atomic_write_json
from hwm.parallel import interrupted, parallel_map

FPS = 20
# reference: the task's plan; random: a random shortest plan per episode; random-goal: a random goal in the task's
# scene per episode (hwm.tasks.scene_goals: never a benchmark goal, never through a held-out plan's end state) and a
# random shortest plan to it.
PLAN_ORDERS = ("reference", "random", "random-goal")


@dataclass
class GenerateJob:
    out: str
    tasks: list[str]
    episodes: int
    seed_start: int
    image_size: int = 128
    cameras: list[str] = field(default_factory=lambda: ["agentview", "wrist"])
    imperfect: float = 0.1  # fraction of episodes with a deliberate missed grasp + retry
    aim_error: float = 0.0  # per pick/take-out: probability of coming down beside the object, then correcting
    aim_offset: tuple[float, float] = (0.015, 0.045)  # how far beside it (m, min/max)
    aim_height: tuple[float, float] = (0.0, 0.0)  # where that descent stops (0 = low, 1 = transfer height)
    plan_order: str = "reference"  # one of PLAN_ORDERS
    place_spot: str = "best"  # off the table: "best" (the packing rule), "random" (any clear spot), "random-surface"
    backend: str = "builtin"  # the simulator (hwm.sim.backends): "builtin" or "libero"
    max_steps: int | None = None  # control steps per episode (None: the env's default limit)

    def __post_init__(self) -> None:
        if self.plan_order not in PLAN_ORDERS:
            raise HwmError(f"plan_order must be one of {PLAN_ORDERS}, not {self.plan_order!r}")
        from hwm.sim.backends import get_backend  # here: the simulator loads only when needed
        from hwm.sim.expert import PLACE_SPOTS

        if self.place_spot not in PLACE_SPOTS:
            raise HwmError(f"place_spot must be one of {PLACE_SPOTS}, not {self.place_spot!r}")
        get_backend(self.backend).check_expert_options(self.imperfect, self.aim_error, self.place_spot)
        if self.plan_order == "random-goal" and self.backend != "builtin":
            raise HwmError("plan_order random-goal needs the built-in simulator (a LIBERO scene is built from its "
                           "task's BDDL file, goal included)")

    def task_and_seed(self, i: int) -> tuple[str, int]:
        return self.tasks[i % len(self.tasks)], self.seed_start + i

    def record(self, index: int) -> Episode:
        return record_episode(self, index)


_ENVS: dict = {}


def _env(task: str, job, max_steps: int | None = None):
    """One cached env per (backend, task, resolution, cameras, step limit) in this worker process."""
    from hwm.sim.backends import get_backend

    backend = getattr(job, "backend", "builtin")  # jobs without the field (recovery) run the built-in simulator
    key = (backend, task, job.image_size, tuple(job.cameras), max_steps)
    if key not in _ENVS:
        _ENVS[key] = get_backend(backend).make_env(task, image_size=job.image_size, cameras=job.cameras,
                                                   terminate_on_success=False, max_steps=max_steps)
    return _ENVS[key]


def frame_recorder(ep: Episode, cameras: list[str], problem, backend: str = "builtin"):
    """An ``on_step`` callback that appends each expert :class:`StepRecord` to ``ep`` as one frame.

    The ``backend`` (:mod:`hwm.sim.backends`) names each camera's feature and turns its frames as its datasets do."""
    from hwm.logic.codec import parse_action
    from hwm.sim.backends import get_backend

    sim = get_backend(backend)
    grounded: dict[str, object] = {}

    def on_step(rec) -> None:
        act = grounded.setdefault(rec.logic_action, parse_action(rec.logic_action, problem))
        images = {sim.camera_keys[c]: sim.dataset_image(rec.observation[f"observation.images.{c}"]) for c in cameras}
        ep.add({
            "observation.state": np.asarray(rec.observation["observation.state"], dtype=np.float32),
            "action": np.asarray(rec.action, dtype=np.float32),
            "logic.state": rec.logic_state_text, "logic.action": rec.logic_action,
            "logic.subtask_index": rec.subtask_index, "logic.keyframe": bool(rec.keyframe),
            "logic.subtask_done": bool(act.effect_holds(rec.logic_state)),
            "logic.attempt": rec.attempt, "logic.injected": bool(rec.injected),
            "logic.target_position": np.asarray(rec.target_position, dtype=np.float32),
        }, images)

    return on_step


def record_episode(job: GenerateJob, index: int) -> Episode:
    from hwm.logic.codec import format_plan
    from hwm.sim.backends import get_backend
    from hwm.sim.expert import Imperfections

    sim = get_backend(job.backend)
    task, seed = job.task_and_seed(index)
    env = _env(task, job, job.max_steps)
    rng = random.Random(seed)
    imperfect = rng.random() < job.imperfect
    # The expert draws a mistake only where its probability is above 0: zeros behave as no imperfections.
    imp = Imperfections(missed_grasp=float(imperfect), aim_error=job.aim_error,
                        aim_offset=tuple(job.aim_offset), aim_height=tuple(job.aim_height),
                        place_spot=job.place_spot, seed=seed)
    plan = list(env.reference_plan)
    own_env = None
    if job.plan_order == "random-goal":
        from hwm.tasks.scene_goals import random_scene_goal

        # The same scene, objects and layout (the episode keeps the task's name, so it replays as the task); its own
        # goal, instruction and plan, from a stream of its own, in an env of its own (closed below).
        spec = random_scene_goal(env.task, random.Random(f"goal {seed}"))
        env = own_env = sim.make_env(spec, image_size=job.image_size, cameras=job.cameras,
                                     terminate_on_success=False, max_steps=job.max_steps)
        plan = spec.reference_actions(spec.problem())
    elif job.plan_order == "random":
        from hwm.logic.planner import random_optimal_plan

        # Its own stream, so that the layout and the imperfections of a seed do not change with the order.
        plan = list(random_optimal_plan(env.task.problem(), random.Random(f"plan-order {seed}")))
    ep = Episode(task, env.task.instruction)
    try:
        result = sim.run_expert(env, plan, seed=seed, imperfections=imp,
                                on_step=frame_recorder(ep, job.cameras, env.task.problem(), job.backend))
    finally:
        if own_env is not None:
            own_env.close()
    ep.meta = {"seed": seed, "task": task, "success": bool(result.success), "q_score": float(result.q_score),
               "imperfect": imperfect, "plan": format_plan(plan),
               "failed_step": result.failed_step, "reason": result.reason,
               "attempts": [s.attempts for s in result.steps], **sim.episode_meta(result)}
    if job.plan_order == "random-goal":
        from hwm.logic.codec import format_state

        ep.meta["goal"] = format_state(env.task.goal)
    return ep


def _work(args: tuple[GenerateJob, int]) -> tuple[int, bool, float]:
    job, index = args
    t0 = time.time()
    ep = job.record(index)
    stage_episode(Path(job.out) / "staging", index, ep, FPS)
    return index, bool(ep.meta["success"]), time.time() - t0


def _saved_job(path: Path, job) -> dict:
    """The settings a folder was generated with; settings added since then read as their defaults."""
    defaults = {f.name: f.default for f in fields(job) if f.default is not MISSING}
    return json.loads(json.dumps(defaults)) | json.loads(path.read_text())


def _init_worker() -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


# What a dataset folder holds; ``force_new`` moves these aside (hwm.provenance.start_run).
DATASET_FILES = ("meta", "data", "videos", "staging", "features", "job.json", "contact_sheet_*.png")
CHECKPOINT_FIELDS = ("policy", "encoder")  # job fields naming model folders (RecoveryJob): hashed, compared


def start_generation(job, out: Path, force_new: bool = False, command: str = "hwm data generate") -> Path | None:
    """Check ``out`` against the settings it was generated with and record this start (``run.json``,
    :mod:`hwm.provenance`; ``job.json`` keeps the settings alone, as before).

    Every job field counts (they all change what is recorded, and the episode count changes the finished
    layout), except ``out``; so do the files of the model folders a job reads (``policy``, ``encoder``).
    Recorded only: the workers (each episode is recorded in one process, seeded by its index). Fields added
    since a folder was made read as their defaults."""
    from hwm.provenance import checkpoint_hashes, start_run

    defaults = {f.name: f.default for f in fields(job) if f.default is not MISSING}
    options = {k: v for k, v in json.loads(json.dumps(asdict(job))).items() if k != "out"}
    checkpoints = {f"--{name}": checkpoint_hashes(getattr(job, name)) for name in CHECKPOINT_FIELDS
                   if getattr(job, name, None)}
    job_file = out / "job.json"
    legacy = None
    if job_file.is_file() and not force_new:
        legacy = (job_file, {k: v for k, v in _saved_job(job_file, job).items() if k != "out"})
    moved = start_run(out, command, options, checkpoints, {}, DATASET_FILES, force_new=force_new,
                      legacy=legacy, defaults={k: v for k, v in json.loads(json.dumps(defaults)).items() if k != "out"})
    atomic_write_json(job_file, asdict(job))
    return moved


def generate(job: GenerateJob, workers: int = 2, keep_staging: bool = False, force_new: bool = False,
             command: str = "hwm data generate") -> dict:
    """Record ``job.episodes`` episodes (``job.record(i)``; any job dataclass with ``out``/``episodes``).

    A folder generated with other settings is refused (one line naming the difference) unless ``force_new``,
    which moves its dataset to ``out/replaced-TIME/`` and starts afresh. Ctrl-C stops the workers and raises
    :class:`hwm.parallel.Interrupted`; the episodes staged so far are kept and the same call resumes."""
    out = Path(job.out)
    out.mkdir(parents=True, exist_ok=True)
    start_generation(job, out, force_new, command)
    info_file = out / "meta/info.json"
    if info_file.is_file() and not (out / "staging").exists():  # finished earlier: nothing to do
        info = load_info(out)
        if info["total_episodes"] == job.episodes:
            info["generation"] = {"seconds_this_run": 0.0, "episodes_this_run": 0, "successes_this_run": 0,
                                  "workers": workers}
            return info
    staging = out / "staging"
    done = set(staged_episodes(staging)) if staging.exists() else set()
    todo = [(job, i) for i in range(job.episodes) if i not in done]
    t0 = time.time()
    ok = 0
    for _, success, _ in parallel_map(_work, todo, workers, f"episodes ({len(done)} already done)", _init_worker):
        ok += success
    elapsed = time.time() - t0
    from hwm.sim.backends import get_backend

    sim = get_backend(getattr(job, "backend", "builtin"))
    info = finalize(out, staging, fps=FPS, robot_type=sim.robot_type, feature_names=sim.feature_names)
    info["generation"] = {"seconds_this_run": elapsed, "episodes_this_run": len(todo),
                          "successes_this_run": ok, "workers": workers}
    atomic_write_json(out / "meta/generation.json", info["generation"])
    if not keep_staging:
        import shutil

        shutil.rmtree(staging, ignore_errors=True)  # finalize copied everything into the final layout
    return info


# ----------------------------------------------------------------------------- annotation
def annotate(root: str | Path, episodes: list[int] | None = None, write: bool = False) -> dict:
    """Replay episodes and compare recorded logical states with re-derived ones; returns the report.

    The results are merged per episode into ``meta/annotation_report.json`` (:mod:`hwm.data.report`): a
    selection replaces those episodes' results and keeps the others'. An empty selection is refused, and so is
    a partial one over an older report without per-episode results (it would shrink it). A Ctrl-C keeps the
    episodes replayed so far (merged) and raises :class:`hwm.parallel.Interrupted`."""
    from hwm.data import report as reports
    from hwm.logic.codec import format_state
    from hwm.sim.backends import get_backend

    reader = DatasetReader(root)
    if episodes is not None:
        episodes = list(episodes)
        if not episodes:
            raise DatasetError(f"{root}: the episode selection is empty, nothing to replay (the report in "
                               f"{reports.REPORT} is left as it is)")
    episodes = list(range(len(reader))) if episodes is None else episodes
    reader.verify(episodes, videos=False)  # a bad file stops here, before any label or report is written
    try:
        old = reports.read_report(root)
    except DatasetError as err:  # unreadable: it holds nothing a merge could keep
        import logging

        logging.getLogger("hwm").warning("%s; replacing it", err)
        old = None
    if old is not None and "per_episode" not in old and sorted(set(episodes)) != list(range(len(reader))):
        raise DatasetError(f"{Path(root) / reports.REPORT} holds results of {old.get('episodes')} episodes without "
                           "per-episode results, which a partial annotation cannot merge into: annotate every "
                           "episode (no --episodes) to replace it")
    envs: dict[tuple[str, str], object] = {}  # (backend, task) -> env: building a LIBERO scene takes seconds
    results: dict[int, dict] = {}
    wrote = False
    try:
        for ep in tqdm(episodes, desc="replay"):
            meta = reader.episodes[ep]["hwm"]
            length = int(reader.episodes[ep]["length"])
            if meta.get("recovery"):  # starts from a state a policy produced: not replayable from its seed
                results[ep] = {"length": length, "skipped": "recovery"}
                continue
            task, seed = meta.get("task"), meta.get("seed")
            if task is None or seed is None:
                raise DatasetError(f"episode {ep} has no task/seed in its metadata: cannot replay it")
            backend = meta.get("backend", "builtin")  # datasets from before the LIBERO backend are built-in
            if (backend, task) not in envs:
                sim = get_backend(backend)
                sim.require()
                envs[backend, task] = sim.make_env(task, cameras=(), terminate_on_success=False, max_steps=10**9)
            env = envs[backend, task]
            env.reset(seed=int(seed))
            actions = reader.column(ep, "action")
            recorded = reader.column(ep, "logic.state") if "logic.state" in reader.frames(ep).column_names else None
            derived = []
            for t in range(len(actions)):
                derived.append(format_state(env.logical_state))  # the classifiers' state, as recorded
                env.step(actions[t])
            if recorded is None or write:
                _write_labels(reader, ep, derived, meta.get("plan"), env)
                wrote = True
            if recorded is not None:
                listed = [{"episode": ep, "frame": t, "recorded": a, "derived": b}
                          for t, (a, b) in enumerate(zip(recorded, derived, strict=True)) if a != b]
                results[ep] = {"length": length, "frames": len(recorded), "agree": len(recorded) - len(listed),
                               "disagreements": listed[:reports.LISTED_PER_EPISODE]}
            else:  # labels written just now: nothing recorded to compare with
                results[ep] = {"length": length, "frames": 0, "agree": 0, "disagreements": []}
    except KeyboardInterrupt:
        path = reports.write_report(root, reports.merge(old, results, len(reader)))
        raise interrupted(f"interrupted after {len(results)} of {len(episodes)} episodes (their results are merged "
                          f"into {path}): run the same command again to replay the selection") from None
    finally:
        for env in envs.values():
            env.close()
    report = reports.merge(old, results, len(reader))
    if wrote:  # new columns: the features, statistics and episodes table follow the data files
        from hwm.data.upgrade import upgrade

        try:
            upgrade(root)
        except DatasetError as err:  # e.g. only some episodes labelled so far
            import logging

            logging.getLogger("hwm").warning("labels written; metadata not refreshed (%s): run `hwm data "
                                             "upgrade %s` once every episode has them", err, root)
    reports.write_report(root, report)
    return report


def _write_labels(reader: DatasetReader, ep: int, states: list[str], plan_text: str | None, env) -> None:
    """Add derived logical labels to an episode's data file (for datasets recorded without them).

    Subtask boundaries come from the plan: subtask m ends at the first frame where its effect holds.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from hwm.logic.codec import parse_plan, parse_state

    table = reader.frames(ep)
    cols = {"logic.state": pa.array(states)}
    if plan_text:
        problem = env.task.problem()
        plan = parse_plan(plan_text, problem)
        m, actions, sub, key, done = 0, [], [], [], []
        for t, text in enumerate(states):
            st = parse_state(text)
            holds = m < len(plan) and plan[m].effect_holds(st)
            actions.append(str(plan[min(m, len(plan) - 1)]))
            sub.append(min(m, len(plan) - 1))
            done.append(bool(holds))
            key.append(bool(holds) or t == len(states) - 1)
            if holds:
                m += 1
        cols |= {"logic.action": pa.array(actions), "logic.subtask_index": pa.array(sub, pa.int64()),
                 "logic.keyframe": pa.array(key), "logic.subtask_done": pa.array(done)}
    for name, col in cols.items():
        if name in table.column_names:
            table = table.set_column(table.column_names.index(name), name, col)
        else:
            table = table.append_column(name, col)
    e = reader.episodes[ep]
    path = reader.root / reader.info["data_path"].format(chunk_index=e["data/chunk_index"],
                                                         file_index=e["data/file_index"])
    with atomic_path(path, keep_suffix=False) as tmp:  # a Ctrl-C mid-write leaves the old file
        pq.write_table(table, tmp)
    reader._frames_cache.pop(ep, None)


__all__ = ["GenerateJob", "annotate", "generate", "record_episode"]
