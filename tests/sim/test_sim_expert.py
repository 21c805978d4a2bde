"""Scripted expert and plan runner on short tasks (cameras off; seconds each)."""

import mujoco
import numpy as np
import pytest

from hwm.logic.codec import format_action
from hwm.seeds import TEST
from hwm.sim.env import TabletopEnv
from hwm.sim.errors import SimError
from hwm.sim.expert import Expert, ExpertRollout, Imperfections, run_expert

SEED = TEST.start


def test_expert_completes_a_short_task_and_yields_records():
    env = TabletopEnv("short/butter_in_basket", cameras=())
    rollout = ExpertRollout(env, seed=SEED)
    records = list(rollout)
    result = rollout.result
    assert result.success, result.summary()
    assert result.q_score == 1.0 and result.failed_step is None
    assert [s.ok for s in result.steps] == [True, True]
    assert len(records) == result.n_steps
    assert [r.t for r in records] == list(range(result.n_steps))
    # Subtask indices run 0, 0, ..., 1, 1 with one keyframe at the end of each subtask.
    idx = [r.subtask_index for r in records]
    assert idx == sorted(idx) and set(idx) == {0, 1}
    keys = [i for i, r in enumerate(records) if r.keyframe]
    assert len(keys) == 2 and keys[-1] == len(records) - 1
    assert records[0].logic_action == format_action(env.reference_plan[0])
    assert records[0].logic_state == env.task.init
    frame = records[5].as_frame()
    assert frame["action"].shape == (5,) and frame["action"].dtype == np.float32
    assert np.all(np.abs(frame["action"]) <= 1.0)
    assert "observation.state" in frame and isinstance(frame["logic.state"], str)


def test_expert_opens_a_drawer_and_takes_out_of_the_basket():
    env = TabletopEnv("short/open_drawer", cameras=())
    result = run_expert(env, seed=SEED)
    assert result.success, result.summary()
    env = TabletopEnv("short/butter_out_of_basket", cameras=())
    result = run_expert(env, seed=SEED)
    assert result.success, result.summary()


def test_injected_missed_grasp_is_retried():
    env = TabletopEnv("short/pick_tomato_sauce", cameras=())
    seen = []
    result = run_expert(env, seed=SEED, imperfections=Imperfections(missed_grasp=1.0),
                        on_step=seen.append)
    assert result.success, result.summary()
    assert result.steps[0].attempts == 2 and not result.steps[0].first_try
    assert any(r.injected for r in seen) and {r.attempt for r in seen} == {0, 1}


def test_an_off_target_descent_is_corrected_sideways_above_the_object():
    env = TabletopEnv("short/pick_tomato_sauce", cameras=())
    seen = []
    result = run_expert(env, seed=SEED, imperfections=Imperfections(aim_error=1.0), on_step=seen.append)
    assert result.success and result.steps[0].first_try, result.summary()
    last = max(i for i, r in enumerate(seen) if r.injected)  # the end of the mistake
    assert not any(r.injected for r in seen[last + 1:])
    q, target = seen[last].observation["observation.state"], seen[last].target_position
    off = np.linalg.norm(q[:2] - target[:2])
    assert 0.012 < off < 0.05  # came down beside the object (aim_offset 1.5-4.5 cm, the arm lags a little)
    assert q[2] < seen[0].observation["observation.state"][2] - 0.1  # and low, just above its top
    # Next, a sideways move at that height brings the fingers over the object before they descend.
    later = next(r.observation["observation.state"] for r in seen[last:]
                 if np.linalg.norm(r.observation["observation.state"][:2] - r.target_position[:2]) < 0.006)
    assert abs(later[2] - q[2]) < 0.02


def test_an_off_target_stop_at_transfer_height_is_corrected_up_there():
    env = TabletopEnv("short/pick_tomato_sauce", cameras=())
    seen = []
    imp = Imperfections(aim_error=1.0, aim_height=(1.0, 1.0))
    result = run_expert(env, seed=SEED, imperfections=imp, on_step=seen.append)
    assert result.success and result.steps[0].first_try, result.summary()
    last = max(i for i, r in enumerate(seen) if r.injected)
    q, target = seen[last].observation["observation.state"], seen[last].target_position
    assert 0.012 < np.linalg.norm(q[:2] - target[:2]) < 0.05
    assert q[2] > target[2] + 0.1  # still at the transfer height, well above the object
    later = next(r.observation["observation.state"] for r in seen[last:]
                 if np.linalg.norm(r.observation["observation.state"][:2] - r.target_position[:2]) < 0.006)
    assert abs(later[2] - q[2]) < 0.02  # re-aimed sideways up there, then descended


def _place_ends(task: str, obj: str, modes: tuple[str, ...], draws: int = 4) -> dict[str, np.ndarray]:
    """Where ``obj`` ends when the task's place is replayed from one state by experts of different seeds."""
    env = TabletopEnv(task, cameras=())
    pick, place = env.reference_plan
    assert run_expert(env, [pick], seed=SEED).steps[0].ok
    start = env.data.qpos.copy(), env.data.qvel.copy(), env.target.copy()
    ends: dict[str, list] = {mode: [] for mode in modes}
    for mode in modes:
        for s in range(draws):
            env.data.qpos[:], env.data.qvel[:], env.target = start[0], start[1], start[2].copy()
            mujoco.mj_forward(env.model, env.data)
            result = run_expert(env, [place], reset=False, check_preconditions=False,
                                imperfections=Imperfections(place_spot=mode, seed=s))
            assert result.success, result.summary()
            ends[mode].append(env.entity_position(obj)[:2].copy())
    return {mode: np.array(xy) for mode, xy in ends.items()}


def test_random_place_spots_spread_a_tray_place_and_keep_its_effect():
    # The packing rule always picks one spot; place_spot="random" (and "random-surface": the tray is a
    # surface) draws clear spots anywhere on the tray.
    ends = _place_ends("short/butter_on_tray", "butter_1", ("best", "random", "random-surface"))
    assert np.ptp(ends["best"], axis=0).max() < 0.005  # deterministic
    assert np.ptp(ends["random"], axis=0).max() > 0.03  # spread over the tray
    assert np.ptp(ends["random-surface"], axis=0).max() > 0.03
    with pytest.raises(SimError, match="place_spot"):
        Imperfections(place_spot="left")


def test_random_surface_spots_keep_the_packing_rule_in_a_container():
    ends = _place_ends("short/butter_in_basket", "butter_1", ("random", "random-surface"))
    assert np.ptp(ends["random-surface"], axis=0).max() < 0.005  # the basket is a container: the rule
    assert np.ptp(ends["random"], axis=0).max() > 0.01


def test_imperfections_reject_bad_values():
    with pytest.raises(SimError, match="aim_error"):
        Imperfections(aim_error=1.5)
    with pytest.raises(SimError, match="aim_offset"):
        Imperfections(aim_error=0.5, aim_offset=(0.04, 0.01))
    with pytest.raises(SimError, match="aim_height"):
        Imperfections(aim_error=0.5, aim_height=(0.5, 1.2))


def test_runner_reports_the_failing_step_and_why():
    env = TabletopEnv("short/butter_in_basket", cameras=())
    problem = env.task.problem()
    bad = [problem.action("put-in", ("butter_1", "basket_1"))]
    result = run_expert(env, bad, seed=SEED)
    assert not result.success and result.failed_step == 0
    assert "precondition (grasped butter_1) does not hold" in result.reason
    assert "step 1 (put-in butter_1 basket_1)" in result.summary()


def test_runner_reports_an_effect_that_does_not_hold(monkeypatch):
    def lazy_pick(self, name, *_):  # a broken primitive: waits instead of grasping
        yield from self._wait(3)
        return ""

    monkeypatch.setattr(Expert, "_pick", lazy_pick)
    env = TabletopEnv("short/pick_tomato_sauce", cameras=())
    result = run_expert(env, seed=SEED, max_attempts=2)
    assert not result.success and result.failed_step == 0
    assert result.steps[0].attempts == 2
    assert "missing (grasped tomato_sauce_1)" in result.reason


def test_expert_completes_a_loho_task():
    env = TabletopEnv("loho/t1", cameras=())
    result = run_expert(env, seed=SEED)
    assert result.success, result.summary()
    assert len(result.steps) == 5


def test_replaying_recorded_actions_reproduces_the_episode():
    env = TabletopEnv("short/front_butter_in_drawer", cameras=(), terminate_on_success=False)
    recs = []
    result = run_expert(env, seed=SEED + 7, on_step=recs.append)
    assert result.success
    final = env.data.qpos.copy()
    replay = TabletopEnv("short/front_butter_in_drawer", cameras=(), terminate_on_success=False)
    replay.reset(seed=SEED + 7)
    for rec in recs:
        assert replay.logical_state == rec.logic_state
        replay.step(rec.action)
    np.testing.assert_array_equal(replay.data.qpos, final)


def test_pick_without_precondition_check_drops_the_wrong_object_first():
    """Recovery from a policy's state: holding the wrong object, the pick releases it and grasps the right one."""
    env = TabletopEnv("loho/t3", cameras=())
    problem = env.task.problem()
    first = problem.action("pick", ("alphabet_soup_1", "table"))
    assert run_expert(env, [first], seed=SEED).failed_step is None
    other = problem.action("pick", ("cream_cheese_1", "table"))
    strict = run_expert(env, [other], seed=SEED, reset=False)
    assert strict.failed_step == 0 and "precondition" in strict.reason
    lenient = run_expert(env, [other], seed=SEED, reset=False, check_preconditions=False)
    assert lenient.failed_step is None, lenient.summary()
    state = env.logical_state
    held = {a.args[0] for a in state if a.predicate == "grasped"}
    assert held == {"cream_cheese_1"}, format_action(other)


def test_a_new_expert_keeps_hold_of_the_object_it_takes_over():
    """A place run by a fresh expert (as after a takeover from a policy mid-step) carries the held object there."""
    env = TabletopEnv("short/cream_cheese_on_tray", cameras=())
    pick, place = env.reference_plan
    assert run_expert(env, [pick], seed=SEED).failed_step is None
    result = run_expert(env, [place], seed=SEED, reset=False)
    assert result.failed_step is None, result.summary()
