"""Predicate classifiers on constructed simulator states."""

from hwm.logic.core import Atom
from hwm.sim.predicates import drawer_opening, lowest_point, touching_objects


def _basket_centre(env):
    site = env.scene.regions["basket_1"].site
    return env.data.site_xpos[site].copy(), env.scene.regions["basket_1"].half


def _clear_gripper(env):
    env.set_gripper(-0.3, -0.4, 0.45)


def test_object_inside_vs_beside_the_basket(basket_env):
    env = basket_env
    _clear_gripper(env)
    centre, half = _basket_centre(env)
    butter = env.scene.objects["butter_1"]
    floor = centre[2] - half[2]
    env.set_object_pose("butter_1", (centre[0] - 0.04, centre[1] + 0.03, floor + butter.half[2]))
    assert Atom("in", ("butter_1", "basket_1")) in env.logical_state
    assert Atom("on", ("butter_1", "table")) not in env.logical_state
    # Beside the basket, on the table.
    env.set_object_pose("butter_1", (centre[0] - 0.2, centre[1], butter.half[2]))
    assert Atom("on", ("butter_1", "table")) in env.logical_state
    assert not any(a.args[:1] == ("butter_1",) and a.predicate == "in" for a in env.logical_state)
    # Held up above the basket (mid-air, not grasped): no location atom at all.
    env.set_object_pose("butter_1", (centre[0], centre[1], floor + 0.3))
    assert not [a for a in env.logical_state if a.args[:1] == ("butter_1",)]


def test_drawer_open_vs_closed_and_inside_the_drawer(cabinet_env):
    env = cabinet_env
    _clear_gripper(env)
    drawer = env.scene.regions["drawer_1"]
    env.set_drawer("drawer_1", 0.16)
    assert {Atom("open", ("drawer_1",))} <= env.logical_state
    assert Atom("closed", ("drawer_1",)) not in env.logical_state
    site = env.data.site_xpos[drawer.site].copy()
    pud = env.scene.objects["chocolate_pudding_1"]
    env.set_object_pose("chocolate_pudding_1",
                        (site[0] - 0.06, site[1], site[2] - drawer.half[2] + pud.half[2]))
    assert Atom("in", ("chocolate_pudding_1", "drawer_1")) in env.logical_state
    env.set_drawer("drawer_1", 0.01)
    assert abs(drawer_opening(env.data, drawer) - 0.01) < 1e-9
    assert Atom("closed", ("drawer_1",)) in env.logical_state
    assert Atom("open", ("drawer_1",)) not in env.logical_state


def test_object_on_the_tray_and_on_the_cabinet_top(tray_env, cabinet_env):
    env = tray_env
    _clear_gripper(env)
    tray = env.data.site_xpos[env.scene.regions["wooden_tray_1"].site].copy()
    top = tray[2] + env.scene.regions["wooden_tray_1"].half[2]
    obj = env.scene.objects["butter_1"]
    env.set_object_pose("butter_1", (tray[0], tray[1], top + obj.half[2]), yaw=0.7)
    assert Atom("on", ("butter_1", "wooden_tray_1")) in env.logical_state
    assert Atom("on", ("butter_1", "table")) not in env.logical_state
    env = cabinet_env
    region = env.scene.regions["cabinet_top_1"]
    site = env.data.site_xpos[region.site]
    bowl = env.scene.objects["black_bowl_1"]
    env.set_object_pose("black_bowl_1", (site[0], site[1], site[2] + region.half[2] + bowl.half[2]))
    assert Atom("on", ("black_bowl_1", "cabinet_top_1")) in env.logical_state


def test_an_object_put_down_on_another_touches_it_and_has_no_location(tray_env):
    env = tray_env
    _clear_gripper(env)
    tray = env.data.site_xpos[env.scene.regions["wooden_tray_1"].site].copy()
    top = tray[2] + env.scene.regions["wooden_tray_1"].half[2]
    soup, butter = env.scene.objects["alphabet_soup_1"], env.scene.objects["butter_1"]
    env.set_object_pose("alphabet_soup_1", (tray[0], tray[1], top + soup.half[2]))
    env.set_object_pose("butter_1", (tray[0], tray[1], top + 2 * soup.half[2] + butter.half[2] - 0.001))
    assert touching_objects(env.scene, env.data, "butter_1") == ["alphabet_soup_1"]
    assert touching_objects(env.scene, env.data, "alphabet_soup_1") == ["butter_1"]
    assert Atom("on", ("alphabet_soup_1", "wooden_tray_1")) in env.logical_state
    assert not [a for a in env.logical_state if a.args[:1] == ("butter_1",)]  # stacked: neither in nor on
    env.set_object_pose("butter_1", (tray[0] + 0.08, tray[1], top + butter.half[2]))
    assert touching_objects(env.scene, env.data, "butter_1") == []
    assert Atom("on", ("butter_1", "wooden_tray_1")) in env.logical_state


def _hold(env, name, z):
    """Put ``name`` at height z between the pads, just touching both."""
    obj = env.scene.objects[name]
    x, y = -0.1, -0.3
    env.set_object_pose(name, (x, y, z), yaw=0.0)
    # Fingers close along the gripper's local y; the butter's narrow side is its y.
    width = 2 * obj.half[1] - 0.001
    env.set_gripper(x, y, z - obj.half[2] + 0.005, 0.0, width)
    return obj


def test_object_held_vs_resting(basket_env):
    env = basket_env
    obj = _hold(env, "butter_1", 0.15)
    state = env.logical_state
    assert Atom("grasped", ("butter_1",)) in state
    assert Atom("handempty") not in state
    assert not [a for a in state if a.predicate in ("on", "in") and a.args[0] == "butter_1"]
    # Squeezed while resting on the table: still on the table, not grasped.
    obj = _hold(env, "butter_1", obj.half[2])
    state = env.logical_state
    assert Atom("on", ("butter_1", "table")) in state
    assert Atom("grasped", ("butter_1",)) not in state
    assert Atom("handempty") in state
    # Mid-air and not held: no location atom.
    _clear_gripper(env)
    env.set_object_pose("butter_1", (-0.1, -0.3, 0.2))
    assert not [a for a in env.logical_state if "butter_1" in a.args]
    assert Atom("handempty") in env.logical_state


def test_tipped_over_object_is_still_on_the_table(basket_env):
    env = basket_env
    _clear_gripper(env)
    obj = env.scene.objects["butter_1"]
    env.set_object_pose("butter_1", (-0.1, -0.3, 0.2))
    # Lie the box on its side: rotate 90 degrees about x, centre at its half width.
    q = env.data.qpos[obj.qpos_adr + 3:obj.qpos_adr + 7]
    q[:] = (0.7071068, 0.7071068, 0.0, 0.0)
    env.data.qpos[obj.qpos_adr + 2] = obj.half[1]
    env.refresh()
    assert abs(lowest_point(env.scene, env.data, obj)) < 1e-6
    assert Atom("on", ("butter_1", "table")) in env.logical_state


def test_every_task_resets_to_its_initial_state():
    # Reset checks that the classified state equals the task's init (it raises otherwise), so
    # each object at rest is in exactly one location.
    from hwm.seeds import TEST
    from hwm.sim.env import TabletopEnv
    from hwm.tasks import list_tasks

    for name in list_tasks():
        env = TabletopEnv(name, cameras=())
        for s in range(2):
            _, info = env.reset(seed=TEST.start + 100 + s)
            assert info["logic.state"] == env.task.init
            for obj in env.scene.objects:
                locs = [a for a in info["logic.state"] if a.predicate in ("on", "in", "grasped")
                        and a.args[0] == obj]
                assert len(locs) == 1, (name, obj, locs)
