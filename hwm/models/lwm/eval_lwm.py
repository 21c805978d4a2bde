"""``hwm eval lwm``: plan success, next-state accuracy, optimality gap and latency on held-out problems.

Suites: the five LoHo tasks (never in training), the held-out short tasks, and random problems
from EVAL seeds. Robustness: the same with a fraction of the initial atoms removed, against the
classical planner given the same incomplete state (its plan is checked from the true state).
"""

from __future__ import annotations

import json
import random
import statistics
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

from tqdm import tqdm

from hwm import seeds
from hwm.errors import PlanningFailed
from hwm.logic.core import Atom, Problem
from hwm.logic.planner import plan
from hwm.logic.validate import check_plan
from hwm.models.lwm.modeling_lwm import LogicalWorldModel
from hwm.models.lwm.search_lwm import SearchConfig, plan_with_lwm


@dataclass(frozen=True)
class EvalProblem:
    suite: str
    name: str
    problem: Problem
    optimal: int


def eval_problems(n_random: int = 30, min_steps: int = 10, max_steps: int = 20) -> list[EvalProblem]:
    from hwm.data.trace_gen import held_out_short_tasks
    from hwm.tasks import list_tasks, load_task, random_problem

    out = []
    for name in list_tasks("loho"):
        spec = load_task(name)
        out.append(EvalProblem("loho", name, spec.problem(), spec.plan_length))
    for name in held_out_short_tasks():
        spec = load_task(name)
        out.append(EvalProblem("short-heldout", name, spec.problem(), spec.plan_length))
    for i in range(n_random):
        g = random_problem(seeds.EVAL.start + i, min_steps, max_steps)
        out.append(EvalProblem(f"random-{min_steps}-{max_steps}", g.spec.name, g.spec.problem(), len(g.solution)))
    return out


def drop_atoms(state: frozenset[Atom], fraction: float, seed: int) -> frozenset[Atom]:
    atoms = sorted(state)
    k = round(len(atoms) * fraction)
    return frozenset(atoms) - frozenset(random.Random(seed).sample(atoms, k))


def _one(model, ep: EvalProblem, cfg: SearchConfig, init: frozenset[Atom]) -> dict:
    result = plan_with_lwm(model, ep.problem, init=init, cfg=cfg)
    check = check_plan(ep.problem, result.actions)  # from the true, complete initial state
    correct_states = sum(
        1 for k in range(min(len(result.actions), len(check.states) - 1))
        if result.states[k + 1] == check.states[k + 1]
    )
    return {"success": check.ok, "length": len(result.actions), "optimal": ep.optimal,
            "seconds": result.seconds, "steps_checked": min(len(result.actions), len(check.states) - 1),
            "states_correct": correct_states, "rejected": result.rejected, "proposals": result.proposals}


def _classical(ep: EvalProblem, init: frozenset[Atom]) -> dict:
    try:
        r = plan(ep.problem, init=init, max_expansions=20_000, timeout_s=20)
        ok = check_plan(ep.problem, r.actions).ok
    except PlanningFailed:
        ok = False
    return {"success": ok}


def summarize(rows: list[dict]) -> dict:
    if not rows:
        return {}
    succ = [r for r in rows if r["success"]]
    out = {"n": len(rows), "success": sum(r["success"] for r in rows) / len(rows)}
    if "seconds" in rows[0]:
        checked = sum(r["steps_checked"] for r in rows)
        out |= {
            "next_state_acc": sum(r["states_correct"] for r in rows) / checked if checked else 0.0,
            "optimality_gap": statistics.mean(r["length"] / r["optimal"] - 1 for r in succ) if succ else None,
            "latency_median_s": statistics.median(r["seconds"] for r in rows),
            "reject_rate": sum(r["rejected"] for r in rows) / max(1, sum(r["proposals"] for r in rows)),
        }
    return out


def evaluate(model: LogicalWorldModel, out: Path, n_random: int = 30, loho_seeds: int = 20,
             dropouts: tuple[float, ...] = (0.1, 0.2, 0.4), ablations: bool = True) -> dict:
    problems = eval_problems(n_random)
    base = SearchConfig()
    configs = {"search": base}
    if ablations:
        configs |= {"greedy": SearchConfig.greedy(), "search-no-judge": SearchConfig(use_judge=False),
                    "search+verifier": SearchConfig(verifier=True)}
    results: dict = {}
    jobs = []
    for name, cfg in configs.items():
        for ep in problems:
            n = loho_seeds if ep.suite == "loho" and name == "search" else 1
            if name != "search" and ep.suite == "short-heldout":
                continue
            for s in range(n):
                jobs.append((name, ep, SearchConfig(**{**asdict(cfg), "seed": s * 1000}), 0.0))
    for frac in dropouts:
        for ep in problems:
            if ep.suite != "short-heldout":
                jobs.append((f"dropout-{frac}", ep, base, frac))
    rows: dict[tuple[str, str], list[dict]] = {}
    for name, ep, cfg, frac in tqdm(jobs, desc="lwm eval"):
        init = drop_atoms(ep.problem.init, frac, zlib.crc32(ep.name.encode())) if frac else ep.problem.init
        rows.setdefault((name, ep.suite), []).append(_one(model, ep, cfg, init))
        if frac:
            rows.setdefault((f"classical-{name}", ep.suite), []).append(_classical(ep, init))
    per_task: dict[str, float] = {}
    for (name, suite), rs in rows.items():
        results.setdefault(name, {})[suite] = summarize(rs)
    # Per LoHo task success over sampling seeds (jobs ran task by task).
    idx = 0
    loho_problems = [ep for ep in problems if ep.suite == "loho"]
    search_loho = rows.get(("search", "loho"), [])
    for ep in loho_problems:
        chunk = search_loho[idx: idx + loho_seeds]
        idx += loho_seeds
        per_task[ep.name] = sum(r["success"] for r in chunk) / max(1, len(chunk))
    results["search"]["loho_per_task"] = per_task
    out.mkdir(parents=True, exist_ok=True)
    (out / "lwm_eval.json").write_text(json.dumps(results, indent=2))
    return results
