import json

import gymnasium as gym
import numpy as np
import pytest

import hwm.sim  # noqa: F401
from hwm.errors import HwmError
from hwm.logic.core import Atom, Problem
from hwm.runtime import ClassicalPlanner, ExpertPolicy, GroundTruthState, Method, PlanOutput, run_episode
from hwm.runtime.planners import split_subtasks

TASK = "short/alphabet_soup_in_basket"  # two steps: pick, put-in


@pytest.fixture(scope="module")
def env():
    e = gym.make("hwm/Tabletop-v0", task=TASK, image_size=32)
    yield e
    e.close()


def _events(path):
    return [json.loads(line) for line in path.open()]


def test_expert_method_runs_a_two_step_task_and_logs_every_decision(env, tmp_path):
    method = Method("expert", GroundTruthState(), ClassicalPlanner(), None, ExpertPolicy())
    lines = []
    r = run_episode(env, method, seed=9_000_000, trace=tmp_path / "t.jsonl", report=lines.append)
    assert r.success and r.q_score == 1.0 and r.state_exact and r.plan_ok
    assert len(r.plan) == 2 and r.subtasks_fired >= 1
    ev = _events(tmp_path / "t.jsonl")
    kinds = [e["event"] for e in ev]
    assert kinds[0] == "estimate" and kinds[1] == "plan" and kinds[-1] == "result"
    assert kinds.count("subtask") == 2
    sub = [e for e in ev if e["event"] == "subtask"]
    assert sub[0]["effect_holds"] and sub[0]["done_probs"][-1] == 1.0
    assert any("1/2" in line for line in lines)
    # per-step gripper poses and the object's position before / after: the pick lifted the soup
    pick, put = sub
    assert len(pick["gripper"]) == pick["steps"] and all(len(q) == 5 for q in pick["gripper"])
    assert len(pick["target_start"]) == 4 and pick["target_end"][2] > pick["target_start"][2] + 0.02
    assert min(q[2] for q in pick["gripper"]) < pick["gripper"][0][2] - 0.1  # it came down to the soup (metres)
    assert pick["gripper"][-1][4] < pick["gripper"][0][4]  # and closed on it
    assert put["target_start"] == pick["target_end"]
    assert put["target_touches"] == []  # the soup is in the basket, on no other object


class _NoPlan:
    def begin_episode(self, seed):
        pass

    def plan(self, problem: Problem, init):
        return PlanOutput([], [], ok=False, reason="no proposal parsed")


class _WrongState:
    """An estimator that misses an atom: the trace must show it."""

    def estimate(self, obs, problem, env):
        truth = env.unwrapped.logical_state
        return frozenset(sorted(truth)[1:])


def test_a_failed_plan_ends_the_episode_cleanly_and_estimation_errors_are_logged(env, tmp_path):
    method = Method("broken", _WrongState(), _NoPlan(), None, ExpertPolicy())
    r = run_episode(env, method, seed=9_000_001, trace=tmp_path / "t.jsonl")
    assert not r.success and not r.plan_ok and r.control_steps == 0 and not r.state_exact
    assert "no proposal" in r.reason
    est = _events(tmp_path / "t.jsonl")[0]
    assert est["event"] == "estimate" and not est["exact"] and est["missing"] != "(none)"


class _StubbornPolicy(ExpertPolicy):
    """Never says done: the runtime must move on at the step limit."""

    def step(self, obs):
        return super().step(obs)[0], 0.0


def test_the_step_limit_advances_when_the_completion_head_never_fires(env, tmp_path):
    method = Method("stubborn", GroundTruthState(), ClassicalPlanner(), None, _StubbornPolicy(), subtask_steps=60)
    r = run_episode(env, method, seed=9_000_002, trace=tmp_path / "t.jsonl")
    assert r.subtasks_fired == 0
    sub = [e for e in _events(tmp_path / "t.jsonl") if e["event"] == "subtask"]
    assert len(sub) == 2 and all(not s["fired"] for s in sub)


def test_split_subtasks_reads_numbered_sentences():
    text = " 1. pick up the butter 1 from the table. 2. put the butter 1 in the basket 1."
    assert split_subtasks(text) == ["pick up the butter 1 from the table", "put the butter 1 in the basket 1"]
    assert split_subtasks("  ") == []


class _BlinkingPolicy(ExpertPolicy):
    """A completion head that is confident on isolated frames only (every 7th step)."""

    def __init__(self):
        super().__init__()
        self.n = 0

    def step(self, obs):
        self.n += 1
        return super().step(obs)[0], float(self.n % 7 == 0)


def test_one_confident_frame_does_not_end_a_subtask_unless_asked(env, tmp_path):
    strict = Method("blink", GroundTruthState(), ClassicalPlanner(), None, _BlinkingPolicy(), subtask_steps=30)
    assert run_episode(env, strict, seed=9_000_003).subtasks_fired == 0
    eager = Method("blink", GroundTruthState(), ClassicalPlanner(), None, _BlinkingPolicy(), subtask_steps=30,
                   completion_steps=1)
    assert run_episode(env, eager, seed=9_000_003).subtasks_fired == 2


class _FailsFirstTry(ExpertPolicy):
    """Does nothing on the first try of each named primitive; ``fire``: its head says done at once."""

    def __init__(self, names, fire=False):
        super().__init__()
        self.names, self.fire, self.tried, self.failing = set(names), fire, set(), False

    def start(self, env, text, action, goal):
        super().start(env, text, action, goal)
        self.failing = action.name in self.names and action.name not in self.tried
        self.tried.add(action.name)

    def step(self, obs):
        if self.failing:
            return self._expert._hold(), float(self.fire)
        return super().step(obs)


def _method(policy, **kw):
    return Method("m", GroundTruthState(), ClassicalPlanner(), None, policy, subtask_steps=120, **kw)


def test_replanning_retries_a_failed_subtask_mid_plan_and_after_the_last_one(env, tmp_path):
    r = run_episode(env, _method(_FailsFirstTry({"put-in"})), seed=9_000_004)
    assert not r.success and r.q_score < 1.0 and r.replans == 0
    lines = []
    r = run_episode(env, _method(_FailsFirstTry({"pick", "put-in"}), replan=True), seed=9_000_004,
                    trace=tmp_path / "t.jsonl", report=lines.append)
    # the failed pick: the state disagrees with the plan; the failed put-in was the last step: no goal
    assert r.success and r.replans == 2
    ev = _events(tmp_path / "t.jsonl")
    subtasks = [e["action"] for e in ev if e["event"] == "subtask"]
    assert subtasks == ["(pick alphabet_soup_1 table)"] * 2 + ["(put-in alphabet_soup_1 basket_1)"] * 2
    assert [e["event"] for e in ev].count("replan") == 2
    assert sum(line.startswith("replan (") for line in lines) == 2
    r = run_episode(env, _method(_FailsFirstTry({"pick", "put-in"}), replan=True, max_replans=1), seed=9_000_004)
    assert not r.success and r.replans == 1


def test_a_subtask_the_head_ended_is_trusted_unless_replan_on_any(env):
    # The head fires on a failed put-in: by default the runtime believes it (the state estimator is the less
    # reliable of the two right after a grasp); with replan_on="any" the estimate overrules it.
    trusting = _method(_FailsFirstTry({"put-in"}, fire=True), replan=True)
    assert run_episode(env, trusting, seed=9_000_005).replans == 0
    r = run_episode(env, _method(_FailsFirstTry({"put-in"}, fire=True), replan=True, replan_on="any"),
                    seed=9_000_005)
    assert r.success and r.replans == 1
    with pytest.raises(HwmError, match="replan_on"):
        _method(ExpertPolicy(), replan_on="sometimes")


def test_replan_on_hand_empty_checks_a_put_in_the_head_ended_but_not_a_pick(env, tmp_path):
    # A put-in whose head fired without its effect: the scene is at rest, so the estimate is checked.
    r = run_episode(env, _method(_FailsFirstTry({"put-in"}, fire=True), replan=True, replan_on="hand-empty"),
                    seed=9_000_005)
    assert r.success and r.replans == 1
    # A pick whose head fired without its effect is trusted (the estimator is least reliable mid-grasp): the
    # check comes after the put-in that follows (which fails for want of the object), not after the pick.
    r = run_episode(env, _method(_FailsFirstTry({"pick"}, fire=True), replan=True, replan_on="hand-empty"),
                    seed=9_000_005, trace=tmp_path / "t.jsonl")
    subtasks = [e["action"] for e in _events(tmp_path / "t.jsonl") if e["event"] == "subtask"]
    assert r.success and r.replans == 1
    assert subtasks == ["(pick alphabet_soup_1 table)", "(put-in alphabet_soup_1 basket_1)"] * 2


class _MisreadsButter(GroundTruthState):
    """The true state, except that butter_1 (not part of the task) is seen in the basket while the gripper
    holds something (the arm hides part of the scene)."""

    def estimate(self, obs, problem, env):
        true = env.unwrapped.logical_state
        if Atom("handempty") in true:
            return true
        return (true - {Atom("on", ("butter_1", "table"))}) | {Atom("in", ("butter_1", "basket_1"))}


def test_replan_from_step_takes_only_the_subtasks_own_object_from_the_estimate(env, tmp_path):
    def run(policy, **kw):
        method = Method("m", _MisreadsButter(), ClassicalPlanner(), None, policy, subtask_steps=120, replan=True, **kw)
        r = run_episode(env, method, seed=9_000_005, trace=tmp_path / "t.jsonl")
        return r, [e for e in _events(tmp_path / "t.jsonl") if e["event"] == "plan"]

    # After a good pick the whole estimate disagrees with the plan (the misread butter): a needless replan,
    # from a state with the butter in the basket; the subtask's own atoms agree, so "step" goes on.
    r, plans = run(ExpertPolicy(), replan_on="any")
    assert r.success and r.replans == 1 and "(in butter_1 basket_1)" in plans[1]["states"][0]
    r, plans = run(ExpertPolicy(), replan_on="any", replan_from="step")
    assert r.success and r.replans == 0
    # A failed pick: "step" replans from the prediction with the estimate's soup (on the table) and an empty hand.
    r, plans = run(_FailsFirstTry({"pick"}), replan_from="step")
    assert r.success and r.replans == 1
    start = plans[1]["states"][0]
    assert "(on alphabet_soup_1 table)" in start and "(handempty)" in start and "(grasped" not in start
    with pytest.raises(HwmError, match="replan_from"):
        _method(ExpertPolicy(), replan_from="guess")


class _WandersFirstTry(_FailsFirstTry):
    """On the first try of each named primitive the gripper drifts up and sideways and never says done."""

    def step(self, obs):
        if self.failing:
            return np.array([0.6, -0.4, 0.5, 0.3, -1.0], dtype=np.float32), 0.0
        return super().step(obs)


def test_a_stuck_pick_is_started_over_from_where_it_began(env, tmp_path):
    def method(**kw):
        return Method("m", GroundTruthState(), ClassicalPlanner(), None, _WandersFirstTry({"pick", "put-in"}),
                      subtask_steps=400, **kw)

    assert not run_episode(env, method(), seed=9_000_006).success  # without retries the wandering pick fails
    lines = []
    r = run_episode(env, method(retry_after=80), seed=9_000_006, trace=tmp_path / "t.jsonl", report=lines.append)
    ev = _events(tmp_path / "t.jsonl")
    retries = [e for e in ev if e["event"] == "retry"]
    pick, put = [e for e in ev if e["event"] == "subtask"]
    # the pick is retried once and then succeeds; the put-in (which starts holding the soup) is never retried
    assert [(e["index"], e["attempt"], e["used"], e["effect_holds"]) for e in retries] == [(0, 1, 80, False)]
    assert pick["retries"] == 1 and pick["effect_holds"] and pick["steps"] > len(pick["gripper"])
    assert put["retries"] == 0 and not put["effect_holds"] and not r.success
    assert sum("retry 1" in line for line in lines) == 1
    # the second attempt began where the first did: position within 1 cm, yaw within 0.05 rad
    first, again = pick["gripper"][0], pick["gripper"][80]
    assert max(abs(a - b) for a, b in zip(first[:3], again[:3], strict=True)) < 0.01
    assert abs(first[3] - again[3]) < 0.05 and abs(first[4] - again[4]) < 0.005
    for bad in ({"retry_from": "elsewhere"}, {"retry_after": -1}):
        with pytest.raises(HwmError, match="retry"):
            method(**bad)
