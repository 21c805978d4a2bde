"""The hierarchical controller: H-WM's two time scales in one loop (docs/architecture.md).

Once per task: estimate the logical state from the image and plan (logical world model). Once per
subtask: ask the visual world model for the latent subgoal f_pred^{m+1} and condition the policy.
Every control step: run the policy and ask its completion head whether a_{m+1} is done; advance when
it fires or when the subtask's step limit runs out. Optionally (not in the paper) re-estimate the
state after a subtask that the completion head did not end (``replan_on="hand-empty"``: also after every
subtask that should leave the gripper empty; ``"any"``: after every subtask) and
replan when it disagrees with the plan's prediction (after the last subtask: when the goal does not hold in it).
Also optional: a hand-empty subtask whose head has not fired after ``retry_after`` steps is started over
(``Method.retry_after``).

Every decision goes to a JSON-lines trace: the estimated vs true state, the plan with its predicted
states and scores, each subtask's completion probabilities, and what the simulator says happened.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hwm.configs import Checked, fraction, ranged
from hwm.errors import HwmError
from hwm.logic.codec import format_action, format_state
from hwm.logic.core import Atom
from hwm.runtime.components import Planner, PlanOutput, StateEstimator, SubgoalModel, SubtaskPolicy
from hwm.sim.expert import Expert, grip_command

COMPLETION_STEPS = 10  # see Method.completion_steps
SUBTASK_STEPS = 600  # see Method.subtask_steps
REPLAN_ON = ("step-limit", "hand-empty", "any")
REPLAN_FROM = ("estimate", "step")
RETRY_FROM = ("start", "home")
CHOICES = {"replan_on": REPLAN_ON, "replan_from": REPLAN_FROM, "retry_from": RETRY_FROM}  # Method's named settings


@dataclass
class Method(Checked):
    """One row of Table 1: which parts run (``None`` = the part is absent). Building one checks every setting
    (its type, a finite number, its range: ``hwm.configs.check_fields``), so that a bad value from the Python API,
    a recipe or the command line is one clear HwmError, not a TypeError or a silent 0% run."""

    name: str
    estimator: StateEstimator
    planner: Planner | None  # None: one subtask conditioned on the whole instruction (unguided VLA)
    subgoal: SubgoalModel | None
    policy: SubtaskPolicy
    completion_threshold: float = fraction(0.5)
    # Consecutive steps above the threshold before the runtime advances. In the demonstrations a
    # subtask goes on for a few frames after its effect first holds (a pick lifts, a put-in backs
    # off), and those frames are the completion head's positives; advancing on the first of them
    # hands the next policy a state it never saw at the start of a segment (a pick barely lifted:
    # the place policy opens the gripper). 10 was chosen on VALID layouts (measured: average
    # Q-Score 26.8 with 2, 42.1 with 6, 44.0 with 10; `hwm eval --split valid`).
    completion_steps: int = ranged(COMPLETION_STEPS, lo=1)
    replan: bool = False
    max_replans: int = ranged(3, lo=0)
    # Which subtask ends may trigger a replan: "step-limit" (only those the completion head did not end),
    # "hand-empty" (those too, and every subtask that should leave the gripper empty: a place, put-in, open or
    # close, whose scene is at rest when the head fires) or "any". In LoHo traces with "any", 61 of
    # 125 replans followed a subtask that had succeeded and that the head had ended; in 51 the object was barely
    # lifted and the state estimator still saw it on the table: "hand-empty" leaves exactly those (picks) out.
    replan_on: str = "step-limit"
    # What a replan starts from: "estimate" (the state estimate, whole) or "step" (the plan's predicted state
    # with the estimate's atoms about the subtask's own object, e.g. the pick's object or the opened drawer).
    # Right after a subtask the gripper still hides part of the scene: in LoHo traces 15 of 18
    # mismatches after a successful place / put-in were misreadings of another object or of the gripper, and a
    # replan from such a state re-picks an object already in place or stops at a goal that does not hold.
    replan_from: str = "estimate"
    # Control steps a subtask may take before the runtime moves on; the episode's own limit (250 x the
    # reference plan's length) still bounds the whole, so a slow step spends time the fast ones saved.
    # Chosen on VALID seeds with the shipped checkpoints (50 LoHo episodes, Q-Score / success): first 400
    # (82.8 / 48.0% against 71.1 / 36.0% with 250: the struggling picks often grasp on a later approach), then
    # 600 (83.6 / 54.0% against 81.2 / 52.0% with 400 on that machine; loho/t5 71.4 / 30 -> 84.3 / 50).
    subtask_steps: int = ranged(SUBTASK_STEPS, lo=1)
    # Not in the paper: a subtask that starts with the hand empty (pick, take-out, open, close) whose completion
    # head has not fired after ``retry_after`` policy steps is started over: the scripted motion of
    # ``Expert.return_to`` takes the gripper to the episode's first pose (``retry_from="home"``) or back to where
    # the subtask started (``"start"``), fingers as they were at the subtask's start, and the policy begins the
    # subtask afresh, at most ``max_retries`` times, inside the same ``subtask_steps`` budget. 0 = off (the paper's
    # runtime; the ``hwm-retry`` method turns it on). Measured on VALID LoHo, retry_after=200: a pick still going
    # after 200 steps held in the end in 32 of 43 from "home", 22 of 41 from "start", 23 of 41 without retries.
    retry_after: int = ranged(0, lo=0)
    max_retries: int = ranged(2, lo=0)
    retry_from: str = "home"

    def __post_init__(self) -> None:
        super().__post_init__()  # types, finite numbers, the ranges declared above
        for name in CHOICES:
            check_choice(name, getattr(self, name))


def check_choice(name: str, value: str) -> None:
    """Refuse a value of one of Method's named settings (:data:`CHOICES`) that is not one of its choices."""
    if value not in CHOICES[name]:
        raise HwmError(f"Method.{name} must be one of {', '.join(CHOICES[name])}, got {value!r}")


@dataclass
class EpisodeResult:
    method: str
    task: str
    seed: int
    success: bool
    q_score: float
    control_steps: int
    plan: list[str]
    plan_ok: bool
    subtasks_fired: int  # subtasks ended by the completion head (not by the step limit)
    state_exact: bool  # the initial estimated state equals the true one
    replans: int = 0
    seconds: float = 0.0
    timing: dict[str, float] = field(default_factory=dict)  # seconds per component, summed
    reason: str = ""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


class TraceLog:
    """JSON lines, one event per line; a no-op without a path."""

    def __init__(self, path: str | Path | None):
        self.path = Path(path) if path else None
        self._f = None
        if self.path:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = self.path.open("w")

    def __call__(self, event: str, **data: Any) -> None:
        if self._f:
            self._f.write(json.dumps({"event": event, **data}, default=_jsonable) + "\n")
            self._f.flush()

    def close(self) -> None:
        if self._f:
            self._f.close()
            self._f = None


def _jsonable(x: Any) -> Any:
    if isinstance(x, frozenset | set):
        return format_state(frozenset(x))
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def reads_images(method: Method) -> bool:
    """Whether any part of the method looks at a camera (the oracle parts declare ``reads_images = False``):
    an env for a method that does not, and records no video, need render nothing."""
    return any(getattr(part, "reads_images", True) for part in (method.estimator, method.subgoal, method.policy)
               if part is not None)


def builtin_only(method: Method) -> str | None:
    """Why the method needs the built-in simulator itself (None if it runs in any backend): a part that says so
    (``builtin_only = "reason"``), or retries, which move the gripper back with the built-in expert."""
    if method.retry_after > 0:
        return "its retries move the gripper back with the built-in expert"
    parts = (method.estimator, method.planner, method.subgoal, method.policy)
    return next((r for part in parts if part is not None and (r := getattr(part, "builtin_only", None))), None)


def run_episode(env: Any, method: Method, seed: int, trace: str | Path | None = None,
                on_frame: Any = None, report: Any = None) -> EpisodeResult:
    """Run one episode of ``method`` in ``env`` (an hwm/Tabletop-v0 or hwm/Libero-v0 env) from layout ``seed``.

    ``on_frame(obs, text)`` is called after every control step (e.g. a video writer), ``report(msg)``
    with one line per subtask (live progress).
    """
    u = env.unwrapped
    if method.retry_after > 0 and not hasattr(u, "target"):
        raise HwmError(f"{method.name}: retry_after needs the built-in simulator (its retries move the gripper "
                       f"back with the built-in expert); {type(u).__name__} has no commanded pose to return to")
    log = TraceLog(trace)
    t_start = time.perf_counter()
    timing = {"estimate": 0.0, "plan": 0.0, "subgoal": 0.0, "policy": 0.0, "sim": 0.0}
    obs, info = env.reset(seed=seed)
    method.policy.begin_episode(seed)
    if method.planner is not None:
        method.planner.begin_episode(seed)
    problem = u.task.problem()
    truth = u.logical_state

    def timed(key: str, fn: Any, *args: Any) -> Any:
        t0 = time.perf_counter()
        out = fn(*args)
        timing[key] += time.perf_counter() - t0
        return out

    estimate = timed("estimate", method.estimator.estimate, obs, problem, env)
    log("estimate", estimated=estimate, true=truth, exact=estimate == truth,
        missing=truth - estimate, extra=estimate - truth)

    def plan_from(state: Any, label: str, failed: str) -> PlanOutput:
        """Plan from ``state``; log the plan and report it as ``label`` (or ``failed``: the reason)."""
        out = _plan(method, problem, state, timed, u.task.instruction)
        log("plan", texts=out.texts, states=[format_state(s) for s in out.states], ok=out.ok,
            reason=out.reason, info=out.info)
        if report:
            report(f"{label} ({len(out.texts)} subtasks): " + "; ".join(out.texts) if out.ok
                   else f"{failed}: {out.reason}")
        return out

    def sim_step(a: np.ndarray, m: int, text: str) -> tuple[dict, bool]:
        """One control step; returns the observation and whether the episode ended."""
        nonlocal steps, info
        t0 = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(a)
        timing["sim"] += time.perf_counter() - t0
        steps += 1
        if on_frame is not None:
            on_frame(obs, f"subtask {m + 1}/{len(plan.texts)}: {text}\n{info['logic.state_text']}")
        return obs, bool(terminated or truncated)

    # The episode's first commanded pose (retry_from="home"); only the built-in env has one.
    home = u.target[:4].copy() if method.retry_after > 0 else None
    plan = plan_from(estimate, "plan", "no plan")
    fired = replans = steps = 0
    ended = False
    m = 0
    while plan.ok and m < len(plan.texts) and not ended:
        text, action = plan.texts[m], plan.actions[m]
        nxt = plan.states[m + 1] if len(plan.states) > m + 1 else None
        goal = None
        if method.subgoal is not None:
            goal = timed("subgoal", method.subgoal.predict, obs, text, nxt, env, action)
        method.policy.start(env, text, action, goal)
        limit = method.subtask_steps if method.planner is not None else u.max_steps
        probs: list[float] = []
        poses: list[list[float]] = []  # the gripper (x, y, z, yaw, opening) before each step, for failure analysis
        target_start = _object_position(u, action)
        done = False
        above = 0  # one confident frame is often a blink of the head; a run of them is not
        may_retry = method.retry_after > 0 and method.planner is not None and _starts_hand_empty(action)
        back_to = (home if method.retry_from == "home" else u.target[:4].copy(),
                   grip_command(float(obs["observation.state"][4]))) if may_retry else None
        used = returned = tried = 0  # control steps of this subtask (the policy's and the returns'), retries
        since = 0  # policy steps since the (re)start
        while used < limit and not ended:
            if may_retry and since >= method.retry_after and tried < method.max_retries:
                tried, since, above = tried + 1, 0, 0
                log("retry", index=m, attempt=tried, used=used, gripper=poses[-1] if poses else None,
                    effect_holds=bool(action.effect_holds(u.logical_state)))  # true state: analysis only
                if report:
                    report(f"  {m + 1}/{len(plan.texts)} {text}: no completion after {method.retry_after} steps, "
                           f"back to the {method.retry_from} pose (retry {tried})")
                for a in Expert(u).return_to(*back_to):
                    obs, ended = sim_step(a, m, text)
                    used, returned = used + 1, returned + 1
                    if ended or used >= limit:
                        break
                method.policy.start(env, text, action, goal)
                continue
            a, p = timed("policy", method.policy.step, obs)
            poses.append([round(float(v), 4) for v in obs["observation.state"][:5]])
            if method.planner is not None:  # the unguided policy has no subtasks to complete
                probs.append(round(float(p), 3))
                above = above + 1 if p > method.completion_threshold else 0
                if above >= method.completion_steps:
                    done = True
                    break
            obs, ended = sim_step(a, m, text)
            used += 1
            since += 1
        fired += done
        effect = bool(action is not None and action.effect_holds(u.logical_state))
        log("subtask", index=m, text=text, action=format_action(action) if action is not None else None,
            fired=done, steps=len(poses) + returned, retries=tried, effect_holds=effect,
            true_state=u.logical_state, predicted_state=nxt, done_probs=probs, gripper=poses,
            target_start=target_start, target_end=_object_position(u, action), target_touches=_touching(u, action),
            **(method.policy.subtask_info() if hasattr(method.policy, "subtask_info") else {}))
        if report:
            how = "done (completion head)" if done else ("episode ended" if ended else "step limit")
            report(f"  {m + 1}/{len(plan.texts)} {text}: {how}; effect {'holds' if effect else 'missing'}")
        m += 1
        may_replan = (method.replan_on == "any" or not done
                      or (method.replan_on == "hand-empty" and action is not None and _hand_empty_after(action)))
        if method.replan and may_replan and not ended and replans < method.max_replans:
            est = timed("estimate", method.estimator.estimate, obs, problem, env)
            if method.replan_from == "step" and nxt is not None and action is not None:
                est = _believe_step(nxt, est, action)
            # Mid-plan: the estimate disagrees with the predicted state. After the last subtask: the goal
            # does not hold in the estimate (a failed last step, e.g. a close-drawer, gets a retry too).
            off_plan = (nxt is not None and est != nxt) if m < len(plan.texts) else not problem.goal <= est
            if off_plan:
                replans += 1
                log("replan", estimated=est, predicted=nxt, true=u.logical_state)
                plan = plan_from(est, "replan", "replan failed")
                m = 0
    success = bool(u.task.goal <= u.logical_state)
    result = EpisodeResult(
        method=method.name, task=u.task.name, seed=seed, success=success,
        q_score=float(info["q_score"]), control_steps=steps, plan=plan.texts, plan_ok=plan.ok,
        subtasks_fired=fired, state_exact=estimate == truth, replans=replans,
        seconds=time.perf_counter() - t_start, timing={k: round(v, 4) for k, v in timing.items()},
        reason=plan.reason if not plan.ok else "",
    )
    log("result", **result.to_json())
    log.close()
    return result


def _object_position(env: Any, action: Any) -> list[float] | None:
    """Where the action's first argument is, when it is a simulated object: x, y, z (metres, world frame) and
    its yaw (radians, about z)."""
    if (name := _subtask_object(env, action)) is None:
        return None
    from hwm.sim.scene import yaw_of

    body = env.scene.objects[name].body
    return [round(float(v), 4) for v in (*env.data.xpos[body], yaw_of(env.data.xquat[body]))]


def _touching(env: Any, action: Any) -> list[str] | None:
    """The other objects the action's first argument touches at the end of the step (a place that put it down
    on another object), or None when that argument is not a simulated object."""
    if (name := _subtask_object(env, action)) is None:
        return None
    from hwm.sim.predicates import touching_objects

    return touching_objects(env.scene, env.data, name)


def _subtask_object(env: Any, action: Any) -> str | None:
    """The action's first argument when it is a simulated object (not a drawer or region), else None."""
    objects = getattr(getattr(env, "scene", None), "objects", {})
    if action is None or not action.args or action.args[0] not in objects:
        return None
    return action.args[0]


def _believe_step(predicted: frozenset, estimate: frozenset, action: Any) -> frozenset:
    """``predicted`` with the atoms about ``action``'s first argument taken from ``estimate``.

    The gripper follows: empty unless the result grasps something. When the estimate says nothing about the
    object, the prediction stands.
    """
    def own(atom: Any) -> bool:
        return atom.args[:1] == action.args[:1]

    seen = frozenset(a for a in estimate if own(a))
    if not seen:
        return predicted
    belief = frozenset(a for a in predicted if not own(a) and a.predicate != "handempty") | seen
    holding = any(a.predicate == "grasped" for a in belief)
    return belief if holding else belief | {Atom("handempty")}


def _starts_hand_empty(action: Any) -> bool:
    """True when ``action`` needs an empty hand (pick, take-out, open, close): starting it over may let go."""
    return action is not None and any(atom.predicate == "handempty" for atom in action.pre)


def _hand_empty_after(action: Any) -> bool:
    """True when ``action`` leaves nothing in the gripper (its effect grasps nothing)."""
    return not any(atom.predicate == "grasped" for atom in action.add)


def _plan(method: Method, problem: Any, init: Any, timed: Any, instruction: str) -> PlanOutput:
    if method.planner is None:
        return PlanOutput([None], [instruction])
    if problem.goal <= init:
        return PlanOutput([], [], [init], reason="the goal already holds")
    return timed("plan", method.planner.plan, problem, init)
