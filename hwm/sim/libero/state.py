"""Our canonical logical state from a LIBERO scene, every step.

LIBERO's own predicates decide where an object is (``_eval_predicate``: ``In``/``On`` a region, ``Open``/``Close``
of an articulated region), exactly as its ``check_success`` does, so a goal we read as reached is one LIBERO
reads as reached. What LIBERO has no predicate for is read from the contacts:

- ``grasped(o)``: both Panda fingers touch ``o`` and ``o`` touches nothing but the gripper (held up by it), as in
  the built-in simulator;
- ``on(o, table)``: ``o`` is not held, is in or on none of the task's other regions and touches the table (LIBERO
  keeps no object state for its table);
- ``closed(d)`` where LIBERO's ``Close`` holds, else ``open(d)`` (LIBERO leaves a half-open drawer neither);
- ``turned-on(s)`` where LIBERO's ``Turnon`` holds for the stove's switch;
- ``handempty``: no object is grasped.

An object that is not held, in no region and off the table (falling, lying on another object) has no location
atom, like in the built-in simulator.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hwm.logic.core import Atom
from hwm.sim.errors import SimError
from hwm.sim.libero.suite import LiberoTask

LEFT, RIGHT, GRIPPER, TABLE = -1, -2, -3, -4  # owners of geoms that are no movable object


class LiberoState:
    """Reads the logical state of one LIBERO env (``env`` is LIBERO's problem, ``ControlEnv.env``)."""

    def __init__(self, env: Any, task: LiberoTask):
        self.env = env
        self.task = task
        self.movables = task.spec.movables
        missing = [o for o in self.movables if o not in env.objects_dict]
        if missing:
            raise SimError(f"{task.name}: object(s) {missing} are not in {task.bddl.name}; it has "
                           f"{sorted(env.objects_dict)}")
        states = env.object_states_dict
        for _, _, region in task.regions:
            if region not in states:
                raise SimError(f"{task.name}: LIBERO region {region!r} is not in {task.bddl.name}; it has "
                               f"{sorted(states)}")
        for _, region in task.drawers + task.switches:
            if region not in states:
                raise SimError(f"{task.name}: LIBERO articulated object or region {region!r} is not in "
                               f"{task.bddl.name}")
        domain = task.spec.problem().domain
        self._on = {r for r, _, _ in task.regions if domain.is_subtype(task.spec.objects[r], "surface")}
        self._owner = self._geom_owners()

    def _geom_owners(self) -> np.ndarray:
        """Per geom id: the index of the movable it belongs to, or LEFT/RIGHT/GRIPPER/TABLE, or a large number."""
        env = self.env
        m = env.sim.model
        owner = np.full(m.ngeom, 1 << 20, dtype=np.int64)
        for i, name in enumerate(self.movables):
            for g in env.objects_dict[name].contact_geoms:
                owner[m.geom_name2id(g)] = i
        gripper = env.robots[0].gripper
        for g in gripper.contact_geoms:
            owner[m.geom_name2id(g)] = GRIPPER
        # robosuite's own grasp test (_check_grasp) asks both finger groups to touch the object.
        for side, key in ((LEFT, "left_finger"), (RIGHT, "right_finger")):
            for g in gripper.important_geoms[key]:
                owner[m.geom_name2id(g)] = side
        for g in table_geoms(env):
            owner[g] = TABLE
        return owner

    def contacts(self) -> np.ndarray:
        """[n_movables, 4] booleans: touches the left fingers, the right fingers, anything but the gripper, the table.

        One pass over MuJoCo's contact list with geom ids (robosuite's ``_check_grasp``/``check_contact`` walk
        it by name once per query)."""
        data = self.env.sim.data._data
        out = np.zeros((len(self.movables), 4), dtype=bool)
        n = data.ncon
        if n:
            pairs = self._owner[data.contact.geom[:n]]
            for a, b in pairs.tolist():
                for me, other in ((a, b), (b, a)):
                    if 0 <= me < len(self.movables):
                        if other == LEFT:
                            out[me, 0] = True
                        elif other == RIGHT:
                            out[me, 1] = True
                        elif other != GRIPPER:
                            out[me, 2] = True
                            if other == TABLE:
                                out[me, 3] = True
        return out

    def grasped(self) -> list[str]:
        c = self.contacts()
        return [o for i, o in enumerate(self.movables) if c[i, 0] and c[i, 1] and not c[i, 2]]

    def __call__(self) -> frozenset[Atom]:
        env = self.env
        atoms: set[Atom] = set()
        c = self.contacts()
        held = False
        for i, obj in enumerate(self.movables):
            if c[i, 0] and c[i, 1] and not c[i, 2]:
                atoms.add(Atom("grasped", (obj,)))
                held = True
                continue
            for ours, predicate, region in self.task.regions:
                if env._eval_predicate([predicate, obj, region]):
                    atoms.add(Atom("on" if ours in self._on else "in", (obj, ours)))
                    break
            else:
                if c[i, 3]:
                    atoms.add(Atom("on", (obj, "table")))
        if not held:
            atoms.add(Atom("handempty"))
        for ours, region in self.task.drawers:
            atoms.add(Atom("closed" if env._eval_predicate(["close", region]) else "open", (ours,)))
        for ours, switch in self.task.switches:
            if env._eval_predicate(["turnon", switch]):
                atoms.add(Atom("turned-on", (ours,)))
        return frozenset(atoms)


def table_geoms(env: Any) -> list[int]:
    """Collision geom ids of the scene's table: the arena's table body and the bodies below it."""
    arena = env.model.mujoco_arena
    body = getattr(arena, "table_body", None)
    if body is None:
        body = getattr(arena, f"{env.workspace_name}_body", None)
    if body is None:
        raise SimError(f"cannot find the table of LIBERO arena {type(arena).__name__}")
    m = env.sim.model._model
    root = m.body(body.get("name")).id
    inside = set()
    for b in range(m.nbody):  # bodies are ordered parents first
        if b == root or int(m.body_parentid[b]) in inside:
            inside.add(b)
    return [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in inside
            and (m.geom_contype[g] or m.geom_conaffinity[g])]
