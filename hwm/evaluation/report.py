"""Table 1 of the paper as Markdown (Q-Score / Success per task and on average, best in bold), a
bar chart of the averages, and where the episodes fail: every subtask's outcome per primitive type, and
the step at which each failed episode first went wrong."""

from __future__ import annotations

import functools
import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from hwm.logic.primitives import GRASP_ACTIONS, PLACE_ACTIONS

OUTCOMES = ("done", "head_fired_wrongly", "step_limit")


def write_table(results: dict[str, Any]) -> str:
    rows = results["methods"]
    tasks = results["tasks"]
    short = [t.split("/")[-1].upper() for t in tasks]
    lines = ["| Method | " + " | ".join(short) + " | Average |", "|---" * (len(tasks) + 2) + "|"]

    def best(values: list[float]) -> float:
        return max(values) if values else -1.0

    cols: dict[str, tuple[float, float]] = {}
    for t in tasks:
        vals = [r["tasks"][t] for r in rows.values() if t in r["tasks"]]
        cols[t] = (best([v["q_score"] for v in vals]), best([v["success"] for v in vals]))
    avg_best = (best([r["q_score"] for r in rows.values()]), best([r["success"] for r in rows.values()]))

    def cell(q: float, s: float, bq: float, bs: float) -> str:
        qs = f"{100 * q:.1f}"
        ss = f"{100 * s:.1f}"
        qs = f"**{qs}**" if abs(q - bq) < 1e-9 else qs
        ss = f"**{ss}**" if abs(s - bs) < 1e-9 else ss
        return f"{qs} / {ss}"

    for name, r in rows.items():
        cells = []
        for t in tasks:
            v = r["tasks"].get(t)
            cells.append(cell(v["q_score"], v["success"], *cols[t]) if v else "–")
        cells.append(cell(r["q_score"], r["success"], *avg_best))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    n = {v["episodes"] for r in rows.values() for v in r["tasks"].values()}
    lines.append("")
    lines.append(f"Q-Score / Success rate (%), {', '.join(map(str, sorted(n)))} episodes per cell "
                 f"({results.get('split', 'eval').upper()} seeds from {results['first_seed']}).")
    ses = [f"{name} ±{100 * r['q_score_se']:.1f} / ±{100 * r['success_se']:.1f}" for name, r in rows.items()
           if "q_score_se" in r]
    if ses:
        lines.append(f"Standard error of the averages: {'; '.join(ses)}.")
    return "\n".join(lines) + "\n"


def write_chart(results: dict[str, Any], path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["methods"]
    names = list(rows)
    x = range(len(names))
    fig, ax = plt.subplots(figsize=(max(5, 1.3 * len(names)), 3.5))
    w = 0.38
    ax.bar([i - w / 2 for i in x], [100 * rows[n]["q_score"] for n in names], w, label="Q-Score")
    ax.bar([i + w / 2 for i in x], [100 * rows[n]["success"] for n in names], w, label="Success rate")
    ax.set_xticks(list(x), names, rotation=20, ha="right")
    ax.set_ylabel("%")
    ax.set_ylim(0, 100)
    ax.set_title("Average over " + ", ".join(t.split("/")[-1] for t in results["tasks"]))
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _trace_events(path: str | Path) -> list[dict]:
    """The events of one JSON-lines trace, parsed once per file version: the report's tables all read the
    same traces, which hold every step's gripper pose (newer traces only)."""
    st = Path(path).stat()
    return _parse_trace(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=256)  # one method's traces; see forget_traces
def _parse_trace(path: str, mtime_ns: int, size: int) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def forget_traces() -> None:
    """Drop the parsed traces (after one method's tables: the next method reads other files)."""
    _parse_trace.cache_clear()


def _subtasks(path: str | Path) -> Iterator[tuple[dict, bool]]:
    """The subtask events of one trace, each with whether the step before it held (True at the start and after
    a (re)plan, which starts from the estimated state)."""
    prev_ok = True
    for event in _trace_events(path):
        if event.get("event") == "plan":
            prev_ok = True
        if event.get("event") == "subtask":
            yield event, prev_ok
            prev_ok = bool(event["effect_holds"])


def _primitive(event: dict) -> str:
    """'(put-in butter_1 drawer_1)' -> 'put-in drawer_1' (the primitive and its target region)."""
    from hwm.errors import CodecError
    from hwm.logic.codec import parse_action_ref

    try:  # older traces log the text only
        name, args = parse_action_ref(event.get("action") or event["text"])
    except CodecError:  # an unmapped sentence, or the unguided policy's whole instruction
        return "(no logical action)"
    return f"{name} {args[-1]}" if args else name


def subtask_outcomes(traces: Iterable[Path]) -> dict[str, dict[str, Any]]:
    """Per primitive type (e.g. 'pick table'), from the runtime's JSON-lines traces: how many subtasks ran
    and the fraction whose effect held at the end (``done``), that the completion head ended although the
    effect did not hold, and that ran to their step limit. Split by whether the step before succeeded:
    after a failure a policy starts from a state no demonstration shows."""
    counts: dict[str, dict[str, int]] = {}
    for path in traces:
        for event, prev_ok in _subtasks(path):
            key = _primitive(event) + ("" if prev_ok else " (after a failed step)")
            c = counts.setdefault(key, {"n": 0, **{o: 0 for o in OUTCOMES}})
            ok = bool(event["effect_holds"])
            c["n"] += 1
            c["done"] += ok
            c["head_fired_wrongly"] += bool(event["fired"]) and not ok
            c["step_limit"] += not event["fired"]
    return {k: {"n": c["n"], **{o: c[o] / c["n"] for o in OUTCOMES}} for k, c in sorted(counts.items())}


def first_failures(traces: Iterable[Path]) -> dict[str, int]:
    """Per episode trace, the first subtask whose effect did not hold, keyed by its primitive type, the step
    before it and how it ended (e.g. 'pick table after put-in drawer_1: step limit'), most frequent first.
    Later failures often only follow from the first one, so this is where to look."""
    counts: dict[str, int] = {}
    for path in traces:
        before = "the start"
        for event in _trace_events(path):
            if event.get("event") != "subtask":
                continue
            if not event["effect_holds"]:
                how = "head fired, effect missing" if event["fired"] else "step limit"
                key = f"{_primitive(event)} after {before}: {how}"
                counts[key] = counts.get(key, 0) + 1
                break
            before = _primitive(event)
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def first_subtask_by_order(traces: Iterable[tuple[Path, str | None]]) -> dict[str, dict[str, int]]:
    """Per (trace, its task's reference first action): whether the episode's first subtask held, split by whether
    the runtime's plan began with the reference plan's first action (the order a task's demonstrations show) or
    with another one. A task without a reference plan (None) is left out."""
    counts: dict[str, dict[str, int]] = {}
    for path, reference in traces:
        if reference is None:
            continue
        first = next((e for e in _trace_events(path) if e.get("event") == "subtask"), None)
        if first is None:
            continue
        same = (first.get("action") or first["text"]) == reference
        c = counts.setdefault("the reference plan's first action" if same else "another first action",
                              {"n": 0, "holds": 0})
        c["n"] += 1
        c["holds"] += bool(first["effect_holds"])
    return dict(sorted(counts.items(), reverse=True))


def write_first_subtask_order_table(per_method: dict[str, dict[str, dict[str, int]]]) -> str:
    lines = ["| Method | the plan begins with | episodes | first subtask holds |", "|---|---|---|---|"]
    for method, rows in per_method.items():
        lines.extend(f"| {method} | {key} | {c['n']} | {c['holds']} ({100 * c['holds'] / c['n']:.0f}%) |"
                     for key, c in rows.items())
    lines += ["", "The episode's first subtask, by whether the runtime's plan begins with the first action of the "
              "task's reference plan or with another one (replans not counted)."]
    return "\n".join(lines) + "\n"


NEAR = 0.03  # metres: the gripper is over the object when its xy is this close to the object's
DOWN = 0.03  # metres: it came down to the object when it got this close above the object's centre
GRASP_ENDINGS = ("object pushed away", "stalled away from it", "hovered above it", "came down, no hold",
                 "never settled over it")


def grasp_ending(event: dict) -> str | None:
    """How a failed pick / take-out ended, from its per-step gripper poses (x, y, z, yaw, opening) and the
    object's position before and after (newer traces; None for older traces and other steps):
    - "object pushed away": the object moved more than NEAR in xy during the step (knocked or dragged);
    - "stalled away from it": the gripper moved less than 1 cm in the last 100 steps, more than NEAR from it
      (pressed against something, e.g. under the cabinet's top after a put-in);
    - "hovered above it": over the object but higher than DOWN above its centre for half of the steps or more
      (it did not commit to the grasp, whether or not it came down late);
    - "came down, no hold": otherwise, it got that low over the object and still holds nothing;
    - "never settled over it": none of these (it wandered beside the object, or went for another one)."""
    import numpy as np

    from hwm.errors import CodecError
    from hwm.logic.codec import parse_action_ref

    if event.get("effect_holds") or not event.get("gripper") or not event.get("target_start"):
        return None
    try:
        name, _ = parse_action_ref(event.get("action") or "")
    except CodecError:
        return None
    if name not in GRASP_ACTIONS:
        return None
    q = np.asarray(event["gripper"], dtype=float)
    start, end = np.asarray(event["target_start"][:3]), np.asarray(event["target_end"][:3])
    if np.linalg.norm(end[:2] - start[:2]) > NEAR:
        return "object pushed away"
    dist = np.linalg.norm(q[:, :2] - end[:2], axis=1)
    tail = q[-100:, :3]
    if len(tail) > 1 and np.linalg.norm(np.diff(tail, axis=0), axis=1).sum() < 0.01 and dist[-1] > NEAR:
        return "stalled away from it"
    over, low = dist < NEAR, q[:, 2] - end[2] <= DOWN
    if (over & ~low).mean() >= 0.5:
        return "hovered above it"
    if (over & low).any():
        return "came down, no hold"
    return "never settled over it"


def grasp_endings(traces: Iterable[Path]) -> dict[str, int]:
    """Per failed pick / take-out in the traces, how it ended (:func:`grasp_ending`), in GRASP_ENDINGS order."""
    counts = dict.fromkeys(GRASP_ENDINGS, 0)
    for path in traces:
        for event in _trace_events(path):
            if event.get("event") == "subtask" and (how := grasp_ending(event)) is not None:
                counts[how] += 1
    return {k: n for k, n in counts.items() if n}


PLACE_ENDINGS = ("the step before failed", "still held", "on another object", "dropped on the table",
                 "in or on another place", "resting on nothing (tilted, on a rim)")


def place_ending(event: dict, prev_ok: bool = True) -> str | None:
    """Where the object of a failed place / put-in ended, from the true state and the objects it touches at the
    end of the step (newer traces; None for older traces and other steps):
    - "the step before failed": the pick before it did not hold, so the place started without the object;
    - "still held": the gripper never let it go;
    - "on another object": it lies on (or against) another object, e.g. put down where an earlier one stands;
    - "dropped on the table": it fell short of the place, or off it;
    - "in or on another place": another container or surface;
    - "resting on nothing (tilted, on a rim)": no in / on atom holds for it."""
    from hwm.errors import CodecError
    from hwm.logic.codec import parse_action_ref, parse_state

    if event.get("effect_holds") or "target_touches" not in event:
        return None
    try:
        name, args = parse_action_ref(event.get("action") or "")
    except CodecError:
        return None
    if name not in PLACE_ACTIONS or not args:
        return None
    if not prev_ok:
        return "the step before failed"
    state = parse_state(event["true_state"])
    obj, region = args[0], args[-1]
    where = [a for a in state if a.predicate in ("in", "on") and a.args[0] == obj]
    if any(a.predicate == "grasped" and a.args == (obj,) for a in state):
        return "still held"
    if event["target_touches"]:
        return "on another object"
    if any(a.args[1] == "table" for a in where) and region != "table":
        return "dropped on the table"
    if where:
        return "in or on another place"
    return "resting on nothing (tilted, on a rim)"


def place_endings(traces: Iterable[Path]) -> dict[str, int]:
    """Per failed place / put-in in the traces, where its object ended (:func:`place_ending`), in
    PLACE_ENDINGS order."""
    counts = dict.fromkeys(PLACE_ENDINGS, 0)
    for path in traces:
        for event, prev_ok in _subtasks(path):
            if (how := place_ending(event, prev_ok)) is not None:
                counts[how] += 1
    return {k: n for k, n in counts.items() if n}


RETRY_BEGAN_HOLDING = "a retry began with the effect holding (it let go)"


def retry_outcomes(traces: Iterable[Path]) -> dict[str, int]:
    """The subtasks the runtime started over (``retry_after``), keyed by primitive type, retries and whether the
    effect held at the end (e.g. 'pick table, 1 retry: effect held'); and RETRY_BEGAN_HOLDING: retries that began
    with the subtask's effect already holding in the true state, which the start-over undid."""
    counts: dict[str, int] = {}
    for path in traces:
        for event in _trace_events(path):
            if event.get("event") == "retry" and event.get("effect_holds"):
                counts[RETRY_BEGAN_HOLDING] = counts.get(RETRY_BEGAN_HOLDING, 0) + 1
            if event.get("event") == "subtask" and (n := event.get("retries", 0)):
                key = (f"{_primitive(event)}, {n} retr{'y' if n == 1 else 'ies'}: "
                       f"effect {'held' if event['effect_holds'] else 'missing'}")
                counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items()))


def write_retry_table(per_method: dict[str, dict[str, int]]) -> str:
    return _count_table(per_method, "Subtasks started over, how they ended", "subtasks",
                        "With `retry_after`: a subtask whose completion head had not fired was taken back to the "
                        "episode's first pose (or, with `retry_from=start`, to where it began) and begun again "
                        "(`hwm.runtime.controller.Method.retry_after`).")


def write_place_ending_table(per_method: dict[str, dict[str, int]]) -> str:
    return _count_table(per_method, "A failed place / put-in left its object", "subtasks",
                        "From the true state and the objects the placed object touches at the end of the step "
                        "(`hwm.evaluation.report.place_ending`).")


def write_grasp_ending_table(per_method: dict[str, dict[str, int]]) -> str:
    return _count_table(per_method, "A failed pick / take-out ended", "subtasks",
                        f"From the gripper's per-step poses in the traces: over the object = within {NEAR * 100:.0f} "
                        f"cm of it in xy; came down = within {DOWN * 100:.0f} cm above its centre "
                        "(`hwm.evaluation.report.grasp_ending`).")


def write_first_failure_table(per_method: dict[str, dict[str, int]]) -> str:
    return _count_table(per_method, "First failed subtask, the step before it, how it ended", "episodes",
                        "For each episode with a failed subtask, the first one (replans included): later failures "
                        "often follow from it.")


def _count_table(per_method: dict[str, dict[str, int]], what: str, unit: str, caption: str) -> str:
    """Markdown: one row per method and counted key, then a blank line and the caption."""
    lines = [f"| Method | {what} | {unit} |", "|---|---|---|"]
    for method, rows in per_method.items():
        lines.extend(f"| {method} | {key} | {n} |" for key, n in rows.items())
    return "\n".join([*lines, "", caption]) + "\n"


def write_subtask_table(per_method: dict[str, dict[str, dict[str, Any]]]) -> str:
    lines = ["| Method | Subtask | n | effect holds | head fired, effect missing | step limit |",
             "|---|---|---|---|---|---|"]
    for method, rows in per_method.items():
        for prim, r in rows.items():
            lines.append(f"| {method} | {prim} | {r['n']} | {100 * r['done']:.0f}% | "
                         f"{100 * r['head_fired_wrongly']:.0f}% | {100 * r['step_limit']:.0f}% |")
    lines.append("")
    lines.append("Every subtask the runtime ran, from the episodes' traces. 'step limit': the completion head never "
                 "fired (the effect may still hold at the end).")
    return "\n".join(lines) + "\n"
