"""The gymnasium environment: API conformance, determinism, layouts and bad input."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hwm.errors import HwmError
from hwm.seeds import TEST
from hwm.sim import ENV_ID, SimError
from hwm.sim.env import MAX_DPOS, STATE_KEY, TabletopEnv, image_key
from hwm.tasks import load_task

SEED = TEST.start


def test_check_env_with_both_cameras():
    env = gym.make(ENV_ID, task="loho/t1", image_size=32, render_mode="rgb_array").unwrapped
    check_env(env, skip_render_check=False)
    assert env.render().shape == (32, 32, 3)
    obs, info = env.reset(seed=SEED)
    assert obs[image_key("agentview")].shape == (32, 32, 3)
    assert obs[image_key("wrist")].dtype == np.uint8
    assert obs[STATE_KEY].shape == (5,) and obs[STATE_KEY].dtype == np.float32
    assert obs[image_key("agentview")].std() > 5  # a real picture, not a blank frame
    assert set(info) >= {"logic.state", "logic.state_text", "success", "q_score"}
    assert info["logic.state"] == env.task.init and info["q_score"] == 0.0
    env.close()


def test_registered_and_cameras_optional():
    env = gym.make(ENV_ID, task="loho/t2", cameras=(), image_size=(24, 40))
    obs, _ = env.reset(seed=SEED)
    assert set(obs) == {STATE_KEY}
    env.close()
    env = gym.make(ENV_ID, task="loho/t2", cameras=("wrist",), image_size=(24, 40))
    obs, _ = env.reset(seed=SEED)
    assert obs[image_key("wrist")].shape == (24, 40, 3)
    env.close()


def _rollout(env, seed, n=15):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    traj = [obs[STATE_KEY]]
    for _ in range(n):
        obs, *_ = env.step(rng.uniform(-1, 1, 5).astype(np.float32))
        traj.append(obs[STATE_KEY])
    return np.stack(traj), env.data.qpos.copy(), obs


def test_reset_and_step_are_deterministic_for_a_seed():
    a = TabletopEnv("loho/t5", image_size=16)
    b = TabletopEnv("loho/t5", image_size=16)
    ta, qa, oa = _rollout(a, SEED)
    tb, qb, ob = _rollout(b, SEED)
    np.testing.assert_array_equal(ta, tb)
    np.testing.assert_array_equal(qa, qb)
    np.testing.assert_array_equal(oa[image_key("agentview")], ob[image_key("agentview")])
    a.reset(seed=SEED + 1)
    layout1 = a.layout
    a.reset(seed=SEED)
    assert a.layout != layout1
    a.close()
    b.close()


def test_layouts_honour_hints_and_spacing():
    for task, (obj_a, obj_b, axis) in {"loho/t1": ("butter_1", "butter_2", 0),
                                       "loho/t4": ("black_bowl_2", "black_bowl_1", 1)}.items():
        env = TabletopEnv(task, cameras=())
        for s in range(8):
            env.reset(seed=SEED + s)
            pos = env.layout.objects
            # front (small x) before back; right (small y) before left
            assert pos[obj_a][axis] < pos[obj_b][axis]
            names = sorted(pos)
            for i, n in enumerate(names):
                for m in names[i + 1:]:
                    d = math.dist(pos[n][:2], pos[m][:2])
                    assert d >= 0.10, (task, s, n, m, d)


def test_objects_that_start_in_a_container_are_in_it():
    env = TabletopEnv("short/butter_out_of_basket", cameras=())
    for s in range(3):
        _, info = env.reset(seed=SEED + s)
        assert ("in", ("butter_1", "basket_1")) in info["logic.state"]


def test_out_of_range_actions_are_clipped_and_bad_ones_rejected():
    env = TabletopEnv("loho/t2", cameras=())
    env.reset(seed=SEED)
    before = env.target.copy()
    env.step(np.array([10.0, 0, 0, 0, 0], dtype=np.float32))
    assert env.target[0] - before[0] == pytest.approx(MAX_DPOS)
    with pytest.raises(SimError, match="NaN"):
        env.step(np.array([0, np.nan, 0, 0, 0]))
    with pytest.raises(SimError, match="shape"):
        env.step(np.zeros(4))
    with pytest.raises(SimError, match="unknown object"):
        env.set_object_pose("buter_1", (0, 0, 0.1))


def test_unknown_task_scene_or_object_is_a_clear_error():
    with pytest.raises(HwmError, match="unknown task"):
        TabletopEnv("loho/t9")
    spec = load_task("loho/t2")
    import dataclasses

    with pytest.raises(SimError, match="unknown scene 'kitchen'"):
        TabletopEnv(dataclasses.replace(spec, scene="kitchen"))
    objects = dict(spec.objects)
    objects["ketchup_1"] = "movable"
    with pytest.raises(SimError, match="no simulator model for object 'ketchup_1'"):
        TabletopEnv(dataclasses.replace(spec, objects=objects))
    objects = dict(spec.objects)
    objects["drawer_1"] = "drawer"
    with pytest.raises(SimError, match="has no drawer 'drawer_1'"):
        TabletopEnv(dataclasses.replace(spec, objects=objects))
    with pytest.raises(SimError, match="camera"):
        TabletopEnv("loho/t2", cameras=("top",))


def test_episode_truncates_at_max_steps():
    env = TabletopEnv("loho/t2", cameras=(), max_steps=3)
    env.reset(seed=SEED)
    flags = [env.step(np.zeros(5, np.float32))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_projected_object_centre_is_where_the_object_is_drawn():
    from hwm.sim.render import project_points

    env = TabletopEnv("short/pick_tomato_sauce", image_size=96, cameras=("agentview",))
    obs, _ = env.reset(seed=TEST.start)
    before = obs[image_key("agentview")].astype(int)
    uv = project_points(env.model, env.data, "agentview", env.entity_position("tomato_sauce_1"))
    env.set_object_pose("tomato_sauce_1", (5.0, 5.0, -1.0))  # far out of view
    after = env.observation()[image_key("agentview")].astype(int)
    rows, cols = np.nonzero(np.abs(before - after).sum(-1) > 30)
    assert len(rows) > 20  # the object covered some pixels
    centre = np.array([cols.mean(), rows.mean()]) / 96 * 2 - 1
    assert np.abs(centre - uv).max() < 0.08, (centre, uv)  # within ~4 px of 96
    with pytest.raises(SimError, match="no camera"):
        project_points(env.model, env.data, "nope", np.zeros(3))
    with pytest.raises(SimError, match="unknown entity"):
        env.entity_position("nothing_1")


def test_wrist_camera_projection_follows_the_gripper_pose():
    from hwm.sim.env import camera_projector

    env = TabletopEnv("short/pick_tomato_sauce", image_size=96, cameras=("wrist",))
    env.reset(seed=TEST.start)
    p = env.entity_position("tomato_sauce_1")
    env.set_gripper(p[0] - 0.05, p[1] + 0.02, p[2] + 0.15)
    before = env.observation()[image_key("wrist")].astype(int)
    q = env.measured_pose()[None]
    uv = camera_projector("short/pick_tomato_sauce", "observation.images.wrist")(p[None], q)[0]
    env.set_object_pose("tomato_sauce_1", (5.0, 5.0, -1.0))
    after = env.observation()[image_key("wrist")].astype(int)
    rows, cols = np.nonzero(np.abs(before - after).sum(-1) > 30)
    centre = np.array([cols.mean(), rows.mean()]) / 96 * 2 - 1
    assert np.abs(uv).max() < 1 and np.abs(centre - uv).max() < 0.15, (centre, uv)
    assert camera_projector("not/a_task", "agentview") is None


def test_the_command_lead_replayed_from_recorded_actions_is_the_envs():
    from hwm.sim.env import command_leads
    from hwm.sim.expert import run_expert

    env = TabletopEnv("short/pick_tomato_sauce", cameras=())
    qs, actions, leads = [], [], []

    def on_step(rec) -> None:  # called after env.step: env.target is the command the *next* action moves
        qs.append(rec.observation["observation.state"])
        actions.append(rec.action)

    env.reset(seed=TEST.start)
    real = env.step
    def step(a):
        leads.append(env.target[:4] - env.measured_pose()[:4])
        return real(a)
    env.step = step
    run_expert(env, [env.reference_plan[0]], reset=False, on_step=on_step)
    replay = command_leads(np.array(qs), np.array(actions))
    assert len(replay) > 20 and np.abs(np.array(leads[: len(replay)])).max() > 0.01  # it leads, by cm
    np.testing.assert_allclose(replay, np.array(leads[: len(replay)]), atol=1e-4)


def _steps(env, actions):
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated, info))
    return out


def _assert_same(xs, ys):
    assert len(xs) == len(ys)
    for (oa, *ra, ia), (ob, *rb, ib) in zip(xs, ys, strict=True):
        assert set(oa) == set(ob)
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
        assert ra == rb and ia == ib


def test_snapshot_restore_continues_exactly():
    env = TabletopEnv("loho/t1", image_size=16)
    env.reset(seed=SEED)
    rng = np.random.default_rng(1)
    _steps(env, rng.uniform(-1, 1, (12, 5)).astype(np.float32))  # mid-motion: velocities, windup, contacts
    snap = env.snapshot()
    actions = rng.uniform(-1, 1, (10, 5)).astype(np.float32)
    first = _steps(env, actions)
    _steps(env, rng.uniform(-1, 1, (7, 5)).astype(np.float32))  # wander off, then come back
    env.restore(snap)
    _assert_same(_steps(env, actions), first)
    # The snapshot is a copy (stepping did not change it) and fits another env of the same task.
    other = TabletopEnv("loho/t1", image_size=16)
    other.reset(seed=SEED + 1)
    other.restore(snap)
    _assert_same(_steps(other, actions), first)
    env.close()
    other.close()


def test_restore_refuses_a_snapshot_of_another_scene():
    a = TabletopEnv("loho/t1", cameras=())
    b = TabletopEnv("short/butter_in_basket", cameras=())
    a.reset(seed=SEED)
    b.reset(seed=SEED)
    with pytest.raises(SimError, match="another task"):
        b.restore(a.snapshot())
