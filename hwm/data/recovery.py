"""``hwm data recover``: DAgger-style recovery demonstrations, by default for the grasp primitives.

Demonstrations alone never show the policy its own mistakes: in the simulator the trained policy
reaches the right object, closes its fingers a centimetre or two beside it and then waits with an
empty, closed gripper, and its completion head sometimes fires there. Here a trained policy runs a
pick / take-out step from a TRAIN-seed layout, and the scripted expert takes over (an intervention,
as in HG-DAgger) from a state the *policy* produced:

- ``miss``: the fingers closed on nothing (opening below ``EMPTY_OPENING`` for a few steps while the
  step's effect does not hold): the expert reopens, rises, re-aims and grasps;
- ``stuck``: the policy's step budget ran out without the effect;
- ``mid``: the policy succeeded; the simulator is rewound to a random earlier moment of its approach
  and the expert finishes from there (corrections on the policy's own state distribution);
- ``drop`` (place / put-in): the policy let go of the object where the step's effect does not hold (on
  another object, over a rim, beside the region); the simulator is rewound to a moment shortly before
  the release, still holding it above the wrong spot, and the expert carries it to a free one.

With ``policy_prefix`` the step *before* the grasp is also run by the policy, the way the runtime runs
it (until the completion head has fired ``COMPLETION_STEPS`` steps in a row): in the hierarchical
runtime a second pick starts where the policy's own put-in or place left the gripper, not where the
expert's would, and in LoHo traces those picks succeeded about half as often as first picks.
If the policy's step fails, the expert's prefix is used instead (``meta.recovery.prefix``).

Only the expert's part is recorded (the policy's actions are not labels), as a one-step episode in the
same LeRobot format as ``hwm data generate``: its frames before the grasp are negatives for the
completion head, which is what the head lacks in rollouts. Episodes start mid-task, so ``hwm data
annotate`` cannot replay them (their metadata says ``recovery``).

A goal-conditioned (H-WM) policy is run with the true f_goal, as ``hwm eval vla`` runs it: φ of the
agent view at the end of the expert's execution of the step from the same state (a snapshot, restored
after), so the recorded states are the ones that policy reaches itself.

Other steps can be given as cases (``--cases loho/t1:4``: its close-drawer after the policy's own put-in,
``loho/t3:3``: a tray place); there a takeover is ``stuck``, ``mid`` or (place / put-in) ``drop``.

The data layer knows no model: ``RecoveryJob.policy_loader`` names (``module:function``) what loads the
policy folder into an object with the :class:`RecoveryPolicy` interface; ``hwm data recover`` passes the
guided VLA's loader.
"""

from __future__ import annotations

import importlib
import random
from dataclasses import dataclass, field
from typing import Any, Protocol

from hwm.data.lerobot_format import Episode
from hwm.errors import HwmError
from hwm.logic.core import Atom
from hwm.logic.primitives import is_grasp, is_place

EMPTY_OPENING = 0.004  # m: fingers this close hold nothing (the thinnest grasp is wider)
EMPTY_STEPS = 3  # consecutive control steps with empty closed fingers = a missed grasp
STABLE_STEPS = 3  # consecutive steps with the effect holding = the policy succeeded
SETTLE_STEPS = 15  # control steps after a release for the effect to hold before it counts as a drop
HELD_SNAPSHOT_EVERY = 5  # control steps between saved states while the policy holds the object
# (task, step) of grasp steps; short-suite scenes and the cluttered LoHo scenes (steps after a first
# put-in/place included), so the data covers the states the hierarchical runtime meets.
DEFAULT_CASES: tuple[tuple[str, int], ...] = (
    ("short/pick_tomato_sauce", 0), ("short/butter_in_basket", 0), ("short/pick_bowl", 0),
    ("short/cream_cheese_on_tray", 0), ("short/pudding_in_drawer", 0),
    ("short/butter_out_of_basket", 0), ("short/butter_out_of_basket", 0),  # twice: the only take-out task
    ("loho/t1", 0), ("loho/t2", 2), ("loho/t3", 0), ("loho/t3", 2),
    ("loho/t4", 4), ("loho/t5", 0),
)
# Grasps that follow a put-in / place / close in the LoHo plans: the cases for ``policy_prefix``.
AFTER_STEP_CASES: tuple[tuple[str, int], ...] = (
    ("loho/t1", 2), ("loho/t2", 2), ("loho/t2", 4), ("loho/t3", 2), ("loho/t3", 4),
    ("loho/t4", 2), ("loho/t4", 4), ("loho/t5", 2), ("loho/t5", 5),
)


def parse_cases(specs: list[str]) -> list[tuple[str, int]]:
    """``["loho/t1:4", ...]`` -> [("loho/t1", 4), ...], checked against each task's reference plan."""
    from hwm.tasks.spec import load_task

    cases = []
    for spec in specs:
        task, sep, step = spec.rpartition(":")
        if not sep or not task or not step.isdigit():
            raise HwmError(f"recovery case {spec!r}: expected TASK:STEP, e.g. loho/t1:4")
        n = len(load_task(task).plan_actions())
        if int(step) >= n:
            raise HwmError(f"recovery case {spec!r}: {task}'s reference plan has {n} steps (0..{n - 1})")
        cases.append((task, int(step)))
    return cases


class RecoveryPolicy(Protocol):
    """What the recovery generator needs of a trained policy (the guided VLA's ``VlaPolicy`` has it)."""

    uses_goal: bool  # conditioned on a subgoal: it gets the true f_goal of each step

    def goal_from_image(self, image: Any) -> Any: ...
    def reset(self, seed: int | None = None) -> None: ...
    def set_command(self, command: Any) -> None: ...
    def step(self, obs: dict, logic_action: str, goal_tokens: Any = None, instruction: str = "") -> Any: ...


@dataclass
class RecoveryJob:
    out: str
    policy: str  # a guided policy folder (RUN/model of the logic or hwm variant)
    episodes: int
    seed_start: int
    cases: list[tuple[str, int]] = field(default_factory=lambda: [list(c) for c in DEFAULT_CASES])
    policy_steps: int = 160  # control steps the policy gets before the expert takes over anyway
    # control steps into the policy's run to rewind to for a "mid" takeover
    rewind_range: list[int] = field(default_factory=lambda: [5, 60])
    # control steps before a wrong release to rewind to for a "drop" takeover
    release_rewind: list[int] = field(default_factory=lambda: [5, 25])
    image_size: int = 128
    cameras: list[str] = field(default_factory=lambda: ["agentview", "wrist"])
    policy_prefix: bool = False  # the step before the grasp is run by the policy, as the runtime runs it
    prefix_steps: int = 250  # its step limit
    encoder: str | None = None  # frozen φ for a goal-conditioned policy (default: the policy's own)
    # "module:function" that loads ``policy`` (folder, encoder) into a RecoveryPolicy; the CLI passes the VLA's
    policy_loader: str = ""
    completion_steps: int = 10  # the runtime's COMPLETION_STEPS: consecutive head firings that end a step
    # inference settings in place of the checkpoint's (a recipe passes its policy stage's own, so that a packaged
    # copy with other settings runs as the stage trained it)
    inference: dict | None = None

    def record(self, index: int) -> Episode:
        return record_recovery(self, index)


_POLICIES: dict = {}  # one loaded policy per worker process (the generator's workers use one thread)


def load_policy(job: RecoveryJob) -> RecoveryPolicy:
    """The job's policy through its ``policy_loader`` (one per worker process)."""
    if job.policy not in _POLICIES:
        module, sep, name = job.policy_loader.partition(":")
        if not sep or not module or not name:
            raise HwmError(f"RecoveryJob.policy_loader must be 'module:function', got {job.policy_loader!r}")
        try:
            loader = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as err:
            raise HwmError(f"RecoveryJob.policy_loader {job.policy_loader!r}: {err}") from None
        _POLICIES[job.policy] = loader(job.policy, job.encoder, job.inference)
    return _POLICIES[job.policy]


def true_goal(env, policy, action):
    """The H-WM policy's f_goal for ``action`` from the current state: φ(agent view after the expert's
    execution of it), the simulator restored afterwards; None for a policy without a goal expert."""
    if not policy.uses_goal:
        return None
    from hwm.sim.expert import run_expert

    u = env.unwrapped
    saved = u.snapshot()
    result = run_expert(env, [action], reset=False, check_preconditions=False)
    image = (result.final_observation or u.observation())["observation.images.agentview"]
    u.restore(saved)
    return policy.goal_from_image(image)


def run_policy_until_takeover(env, policy, action, text: str, job: RecoveryJob, rng: random.Random
                              ) -> tuple[str, int]:
    """Run ``policy`` on ``action``; leave the simulator in the takeover state; return (kind, step)."""
    u = env.unwrapped
    rewind_at = rng.randint(job.rewind_range[0], job.rewind_range[1])
    saved = None
    obs = u.observation()
    goal = true_goal(env, policy, action)
    policy.reset(seed=rng.randrange(2**31))
    policy.set_command(u.target)
    empty = stable = 0
    grasp = is_grasp(action)  # closed empty fingers mean a missed grasp only on a grasp step
    held_atom = Atom("grasped", (action.args[0],)) if is_place(action) else None
    held_snaps: list[tuple[int, dict]] = []  # (step, state) while the object to put down is held
    released_at: int | None = None
    state = u.logical_state
    for t in range(job.policy_steps):
        if t == rewind_at:
            saved = u.snapshot()
        if held_atom is not None and held_atom in state and t % HELD_SNAPSHOT_EVERY == 0:
            held_snaps.append((t, u.snapshot()))
        out = policy.step(obs, text, goal, instruction=u.task.instruction)
        obs, _, _, _, info = env.step(out.action)
        state = info["logic.state"]
        holds = bool(action.effect_holds(state))
        stable = stable + 1 if holds else 0
        empty = empty + 1 if (grasp and not holds and u.measured_pose()[4] < EMPTY_OPENING) else 0
        if empty >= EMPTY_STEPS:
            return "miss", t + 1
        if stable >= STABLE_STEPS:
            if saved is None:  # succeeded before the rewind point: the expert starts where the policy began
                return "start", 0
            u.restore(saved)
            return "mid", rewind_at
        if held_atom is not None:
            released_at = None if held_atom in state else (t if released_at is None else released_at)
            if released_at is not None and t - released_at >= SETTLE_STEPS and held_snaps:
                before = released_at - rng.randint(job.release_rewind[0], job.release_rewind[1])
                at, snap = next(((a, s) for a, s in reversed(held_snaps) if a <= before), held_snaps[0])
                u.restore(snap)
                return "drop", at
    return "stuck", job.policy_steps


def run_step_like_runtime(env, policy, action, text: str, job: RecoveryJob, rng: random.Random) -> bool:
    """Run ``policy`` on ``action`` until its head fires ``job.completion_steps`` times in a row (or the step
    limit); return whether the step's effect holds then."""
    u = env.unwrapped
    goal = true_goal(env, policy, action)
    obs = u.observation()
    policy.reset(seed=rng.randrange(2**31))
    policy.set_command(u.target)
    above = 0
    for _ in range(job.prefix_steps):
        out = policy.step(obs, text, goal, instruction=u.task.instruction)
        obs, _, _, _, _ = env.step(out.action)
        above = above + 1 if out.done_prob > 0.5 else 0
        if above >= job.completion_steps:
            break
    return bool(action.effect_holds(u.logical_state))


def _prefix(env, job: RecoveryJob, plan: list, step: int, seed: int, rng: random.Random) -> str:
    """Bring the simulator to the start of ``plan[step]``; return who ran the step before it
    ("policy", "expert", "none") or "failed"."""
    from hwm.logic.codec import format_action
    from hwm.sim.expert import run_expert

    env.reset(seed=seed)
    if step == 0:
        return "none"
    if job.policy_prefix:
        if step == 1 or run_expert(env, plan[: step - 1], seed=seed, reset=False).failed_step is None:
            prev = plan[step - 1]
            if run_step_like_runtime(env, load_policy(job), prev, format_action(prev), job, rng):
                return "policy"
        env.reset(seed=seed)  # the policy's step failed: fall back to the expert's prefix
    return "expert" if run_expert(env, plan[:step], seed=seed, reset=False).failed_step is None else "failed"


def record_recovery(job: RecoveryJob, index: int) -> Episode:
    from hwm.data.generate import _env, frame_recorder
    from hwm.logic.codec import format_action, format_plan
    from hwm.sim.expert import run_expert

    task, step = job.cases[index % len(job.cases)]
    seed = job.seed_start + index
    env = _env(task, job, max_steps=10**9)  # policy steps + expert retries: no episode limit
    plan = env.reference_plan
    if step >= len(plan):
        raise HwmError(f"recovery case ({task}, {step}): the task's plan has only {len(plan)} steps")
    action = plan[step]
    rng = random.Random(seed)
    prefix = _prefix(env, job, plan, step, seed, rng)
    kind, takeover_t = "prefix-failed", 0
    if prefix != "failed":  # (a failed prefix leaves a state the expert's step may not apply to: the fallback below)
        kind, takeover_t = run_policy_until_takeover(env, load_policy(job), action,
                                                     format_action(action), job, rng)

    def expert_step(check_preconditions: bool):
        ep = Episode(task, env.task.instruction)
        result = run_expert(env, [action], seed=seed, reset=False, check_preconditions=check_preconditions,
                            on_step=frame_recorder(ep, job.cameras, env.task.problem()))
        return ep, result

    # No precondition check: a policy holding the wrong object is exactly a state to recover from.
    ep, result = expert_step(check_preconditions=False)
    if len(ep) == 0:  # the policy spoilt the step (e.g. knocked the object off its support): plain demo
        kind = "fallback"
        env.reset(seed=seed)
        if step > 0:
            run_expert(env, plan[:step], seed=seed, reset=False)
        ep, result = expert_step(check_preconditions=True)
        if len(ep) == 0:
            raise HwmError(f"recovery case ({task}, {step}) seed {seed}: the expert cannot start the step "
                           f"({result.reason})")
    ep.meta = {"seed": seed, "task": task, "success": result.failed_step is None,
               "q_score": float(result.q_score), "imperfect": kind in ("miss", "stuck"),
               "plan": format_plan([action]), "failed_step": result.failed_step, "reason": result.reason,
               "attempts": [s.attempts for s in result.steps],
               "recovery": {"kind": kind, "takeover_step": takeover_t, "plan_step": step,
                            "policy": job.policy, "prefix": prefix}}
    return ep


def generate_recovery(job: RecoveryJob, workers: int = 2, force_new: bool = False) -> dict:
    """Record ``job.episodes`` recovery episodes with the demonstrations' generator (staged, resumable; the
    policy's and encoder's files are hashed into ``run.json``, so a retrained policy is not mixed in)."""
    from hwm.data.generate import generate

    load_policy(job)  # fail here, before starting workers, if the policy cannot drive this generator
    return generate(job, workers=workers, force_new=force_new, command="hwm data recover")


def takeover_counts(root: str) -> dict[str, int]:
    from hwm.data.lerobot_format import DatasetReader

    kinds: dict[str, int] = {}
    for e in DatasetReader(root).episodes:
        k = e["hwm"].get("recovery", {}).get("kind", "none")
        kinds[k] = kinds.get(k, 0) + 1
    return kinds


__all__ = ["AFTER_STEP_CASES", "DEFAULT_CASES", "RecoveryJob", "RecoveryPolicy", "generate_recovery", "load_policy",
           "parse_cases", "record_recovery", "takeover_counts"]
