"""hwm/Libero-v0 on real LIBERO (needs `make setup-libero`; skipped without the extra): the env builds, reads our
logical state from LIBERO's predicates, steps, and one expert primitive works. About a minute on one core."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import hwm.sim.libero  # noqa: F401  (registers hwm/Libero-v0)
from hwm.errors import TaskError
from hwm.logic.core import Atom
from hwm.seeds import TEST
from hwm.sim.errors import SimError
from hwm.sim.libero.suite import libero_available

pytestmark = [pytest.mark.libero,
              pytest.mark.skipif(not libero_available(), reason="needs the LIBERO extra (make setup-libero)")]

SEED = TEST.start


@pytest.fixture(scope="module")
def env():
    e = gym.make("hwm/Libero-v0", task="libero-loho/t1", cameras=())
    yield e.unwrapped
    e.close()


def _put(env, name: str, xyz) -> None:
    """Teleport a LIBERO object (upright, at rest) and re-read the state."""
    joint = env.domain.objects_dict[name].joints[-1]
    env.sim.data.set_joint_qpos(joint, np.array([*xyz, 1.0, 0.0, 0.0, 0.0]))
    env.sim.data.set_joint_qvel(joint, np.zeros(6))
    env.refresh()


def test_reset_reads_the_task_initial_state_and_repeats_per_seed(env):
    obs, info = env.reset(seed=SEED)
    assert info["logic.state"] == env.task.init
    assert not info["success"] and not info["libero.success"]
    first = env.sim.get_state().flatten()
    env.step(np.array([1, 0, 0, 0, 0, 0, 1.0]))
    env.reset(seed=SEED)
    assert np.array_equal(env.sim.get_state().flatten(), first)
    assert set(obs) == {"observation.state"} and obs["observation.state"].shape == (8,)
    assert env.observation_space.contains(obs)


def test_step_checks_and_clips_actions(env):
    env.reset(seed=SEED)
    _, reward, terminated, truncated, info = env.step(np.full(7, 5.0))  # clipped to [-1, 1]
    assert info["step"] == 1 and reward == 0.0 and not terminated and not truncated
    with pytest.raises(SimError, match="NaN"):
        env.step(np.array([0, 0, np.nan, 0, 0, 0, 0]))
    with pytest.raises(SimError, match="shape"):
        env.step(np.zeros(5))


def test_the_state_follows_libero_predicates_and_its_success(env):
    env.reset(seed=SEED)
    drawer = env.entity_position("drawer_1")
    _put(env, "butter_1", (drawer[0] - 0.04, drawer[1] + 0.03, drawer[2] - 0.01))
    assert Atom("in", ("butter_1", "drawer_1")) in env.logical_state
    assert env.domain._eval_predicate(["in", "butter_1", "wooden_cabinet_1_top_region"])
    assert Atom("on", ("butter_1", "table")) not in env.logical_state
    _put(env, "chocolate_pudding_1", (drawer[0] + 0.04, drawer[1] + 0.03, drawer[2] - 0.01))
    assert not env.info()["success"] and not env.libero_success  # the drawer is still open
    env.sim.data.set_joint_qpos("wooden_cabinet_1_top_level", 0.005)  # LIBERO's Close: above 0
    env.refresh()
    assert Atom("closed", ("drawer_1",)) in env.logical_state
    drawer = env.entity_position("drawer_1")  # the objects stayed where they were: put them in again
    _put(env, "butter_1", (drawer[0] - 0.04, drawer[1], drawer[2] - 0.01))
    _put(env, "chocolate_pudding_1", (drawer[0] + 0.04, drawer[1], drawer[2] - 0.01))
    assert env.info()["success"] and env.libero_success


def test_snapshot_and_restore_continue_alike(env):
    env.reset(seed=SEED)
    action = np.array([0.3, -0.2, -0.4, 0, 0, 0.1, 1.0])
    snap = env.snapshot()
    a = [env.step(action)[0]["observation.state"] for _ in range(3)]
    env.restore(snap)
    b = [env.step(action)[0]["observation.state"] for _ in range(3)]
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_the_expert_picks_the_butter(env):
    from hwm.sim.libero.expert import LiberoExpert

    env.reset(seed=SEED)
    action = env.task.problem().action("pick", ("butter_1", "table"))
    expert = LiberoExpert(env)
    for a in expert.execute(action):
        env.step(a)
    assert Atom("grasped", ("butter_1",)) in env.logical_state
    assert env.entity_position("butter_1")[2] > env.entity_position("table")[2] + 0.05


def test_the_wrist_turns_as_predicted_and_grasp_yaws_keep_it_off_its_limits(env):
    """The expert's first-order model of the wrist joint (the hand's yaw is the arm's azimuth plus the wrist's
    turn) matches a real turn, and of two equal grasp yaws (modulo pi) it takes the one the wrist reaches with
    room: a turn past the wrist's limit twists the other joints to theirs and the arm stalls above the object."""
    import math

    from hwm.sim.libero.expert import LiberoExpert

    env.reset(seed=SEED)
    expert = LiberoExpert(env)
    wrist = expert.model.joint("robot0_joint7").id
    low, high = expert.model.jnt_range[wrist]
    adr = expert.model.jnt_qposadr[wrist]
    start = float(env.sim.data._data.qpos[adr])
    yaw = expert._measured_yaw() + 0.9
    predicted = expert.wrist_after(yaw)
    expert.yaw = yaw
    for a in expert._move(expert.pos(), max_steps=150):
        env.step(a)
    reached = float(env.sim.data._data.qpos[adr])
    assert abs(reached - start) > 0.6  # it turned
    assert abs(reached - predicted) < 0.15
    # The same grasp half a turn round: of the two, the one with more room to the limits.
    for y in (expert._measured_yaw() + 2.0, expert._measured_yaw() - 2.0):
        chosen = expert.wrist_yaw(y)
        other = y + math.pi if chosen == y else y
        assert math.isclose(math.cos(2 * chosen), math.cos(2 * y), abs_tol=1e-9)
        room = [min(expert.wrist_after(v) - low, high - expert.wrist_after(v)) for v in (chosen, other)]
        assert room[0] >= room[1] and room[0] > 0


def test_cameras_give_upright_images_in_fast_rendering():
    e = gym.make("hwm/Libero-v0", task="libero-loho/t3", image_size=64, rendering="fast")
    try:
        obs, _ = e.reset(seed=SEED)
        for key in ("observation.images.agentview", "observation.images.wrist"):
            img = obs[key]
            assert img.shape == (64, 64, 3) and img.dtype == np.uint8 and img.std() > 5
        agent = obs["observation.images.agentview"].astype(float)
        # Upright: the robot and the room are at the top of LIBERO's agent view, the table fills the bottom.
        assert agent[-16:].std(axis=(0, 1)).mean() < agent[:16].std(axis=(0, 1)).mean()
        obs, *_ = e.step(np.zeros(7))
        assert e.observation_space.contains(obs)
    finally:
        e.close()


def test_libero_10_starts_from_libero_init_states_and_reads_the_stove():
    from hwm.sim.libero.suite import init_states, load_libero_task

    e = gym.make("hwm/Libero-v0", task="libero-10/t9", cameras=()).unwrapped  # both moka pots, the stove on
    try:
        states = init_states(e.libero_task)
        assert states.shape[0] == 50
        _, info = e.reset(options={"init_state_index": 3})
        assert info["logic.state"] == e.task.init  # (turned-on flat_stove_1) read from LIBERO's Turnon
        assert Atom("turned-on", ("flat_stove_1",)) in info["logic.state"]
        np.testing.assert_allclose(e.sim.get_state().flatten()[1:], states[3][1:], atol=0.05)
        with pytest.raises(SimError, match="init_state_index 50 is out of range"):
            e.reset(options={"init_state_index": 50})
    finally:
        e.close()
    with pytest.raises(TaskError, match="no init states"):
        init_states(load_libero_task("libero-loho/t1"))


def test_libero_10_problem_files_are_the_packages():
    from libero.libero import get_libero_path

    from hwm.sim.libero.suite import load_libero_task

    for i in range(1, 11):
        task = load_libero_task(f"libero-10/t{i}")
        name = task.init_states.split("/", 1)[1]
        shipped = Path(get_libero_path("bddl_files")) / "libero_10" / f"{name}.bddl"
        assert task.bddl.read_text() == shipped.read_text(), task.name


def test_the_expert_takes_a_moka_pot_by_its_handle():
    from hwm.sim.libero.expert import LiberoExpert

    e = gym.make("hwm/Libero-v0", task="libero-10/t9", cameras=()).unwrapped
    try:
        e.reset(options={"init_state_index": 0})
        expert = LiberoExpert(e)
        site, _, _ = expert.plan_grasp("moka_pot_1")
        origin = expert._body_xy("moka_pot_1")
        assert np.linalg.norm(site[:2] - origin) > 0.04  # the handle, not the body's middle or its lid
        for a in expert.execute(e.task.problem().action("pick", ("moka_pot_1", "table"))):
            e.step(a)
        assert Atom("grasped", ("moka_pot_1",)) in e.logical_state
    finally:
        e.close()


def test_the_expert_turns_the_stove_on():
    from hwm.sim.libero.expert import LiberoExpert

    e = gym.make("hwm/Libero-v0", task="libero-10/t3", cameras=()).unwrapped
    try:
        _, info = e.reset(options={"init_state_index": 0})
        assert Atom("turned-on", ("flat_stove_1",)) not in info["logic.state"]
        expert = LiberoExpert(e)
        for a in expert.execute(e.task.problem().action("turn-on", ("flat_stove_1",))):
            e.step(a)
        assert Atom("turned-on", ("flat_stove_1",)) in e.logical_state  # LIBERO's Turnon: the knob past 0.5 rad
        assert Atom("on", ("moka_pot_1", "table")) in e.logical_state  # nothing else moved
    finally:
        e.close()
