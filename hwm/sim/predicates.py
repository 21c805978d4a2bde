"""Predicate classifiers: the ground atoms of the tabletop domain from the simulator state.

These are the annotation pipeline of the paper: every control step the environment turns MuJoCo's
state into a logical state X_t. All functions read ``data`` after ``mj_forward``/``mj_step`` (they
use positions and the contact list) and never change it.

Rules (thresholds in metres):

- ``grasped(o)``: both finger pads touch ``o`` and ``o`` touches nothing else, i.e. it is held up
  by the fingers alone. An object squeezed while still on the table, or pressed onto a surface
  while being released, is not grasped (it is resting).
- ``in(o, c)``: ``o`` is not grasped, its centre lies over the inside footprint of container ``c``
  (the region site box; for a drawer it moves with the drawer) and its lowest point is between
  the container's floor (- 2 cm) and its rim (- 1 cm).
- ``on(o, s)``: ``o`` is not grasped and not in a container, ``s`` is the highest surface whose
  footprint contains ``o``'s centre and whose top is not above ``o``'s lowest point (+ 1 cm), and
  ``o``'s lowest point is within 1.5 cm of that top (it rests there; tipped-over objects count).
- ``open(d)`` / ``closed(d)``: the drawer's slide joint is opened by >= / < 2.5 cm.
- ``handempty``: no object is grasped.

So an object at rest is in exactly one of on/in/grasped. An object falling, mid-air and not
grasped, or lying on top of another object, has no location atom at that instant: the state is
then partial, which downstream users (metrics, the logical world model) must tolerate.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from hwm.logic.core import Atom
from hwm.sim.scene import ObjectInfo, RegionInfo, Scene

CLOSED_BELOW = 0.025  # m of drawer opening
REST_TOL = 0.015  # lowest point within this of a surface's top: resting on it
SUPPORT_SLACK = 0.01  # a surface may be this much above the lowest point (penetration, tilt)
FLOOR_TOL = 0.02
RIM_MARGIN = 0.01


def lowest_point(scene: Scene, data: mujoco.MjData, obj: ObjectInfo) -> float:
    """World z of the object's lowest point (its collision geom's extent along z)."""
    g = obj.geom
    cz = data.geom_xpos[g, 2]
    r = data.geom_xmat[g].reshape(3, 3)[2]  # third row: z components of the geom's axes
    if obj.shape == "box":
        return float(cz - abs(r[0]) * obj.half[0] - abs(r[1]) * obj.half[1]
                     - abs(r[2]) * obj.half[2])
    c = min(1.0, abs(r[2]))
    return float(cz - c * obj.half[2] - math.sqrt(max(0.0, 1.0 - c * c)) * obj.half[0])


def region_local(data: mujoco.MjData, region: RegionInfo, point: np.ndarray) -> np.ndarray:
    """``point`` in the region site's frame."""
    rot = data.site_xmat[region.site].reshape(3, 3)
    return rot.T @ (point - data.site_xpos[region.site])


def over_footprint(data: mujoco.MjData, region: RegionInfo, point: np.ndarray,
                   margin: float = 0.0) -> bool:
    local = region_local(data, region, point)
    return abs(local[0]) <= region.half[0] - margin and abs(local[1]) <= region.half[1] - margin


def surface_top(data: mujoco.MjData, region: RegionInfo) -> float:
    return float(data.site_xpos[region.site, 2] + region.half[2])


def drawer_opening(data: mujoco.MjData, drawer: RegionInfo) -> float:
    return float(data.qpos[drawer.joint_qpos])


def is_closed(data: mujoco.MjData, drawer: RegionInfo) -> bool:
    return drawer_opening(data, drawer) < CLOSED_BELOW


def contacts(scene: Scene, data: mujoco.MjData) -> dict[str, tuple[bool, bool, bool]]:
    """Per object: (touches the left pad, touches the right pad, touches anything else)."""
    body_to_obj = {o.body: name for name, o in scene.objects.items()}
    out = {name: [False, False, False] for name in scene.objects}
    n = data.ncon
    if n:
        pairs = data.contact.geom[:n]
        bodies = scene.model.geom_bodyid[pairs]
        for (g1, g2), (b1, b2) in zip(pairs.tolist(), bodies.tolist(), strict=True):
            for b, og, ob in ((b1, g2, b2), (b2, g1, b1)):
                name = body_to_obj.get(b)
                if name is None:
                    continue
                if og == scene.left_pad:
                    out[name][0] = True
                elif og == scene.right_pad:
                    out[name][1] = True
                elif ob not in scene.gripper_bodies:
                    out[name][2] = True
    return {k: (v[0], v[1], v[2]) for k, v in out.items()}


def touching_objects(scene: Scene, data: mujoco.MjData, name: str) -> list[str]:
    """The other movable objects that object ``name`` is in contact with (e.g. the one it was put down on)."""
    body_to_obj = {o.body: n for n, o in scene.objects.items()}
    own = scene.objects[name].body
    out: set[str] = set()
    for b1, b2 in scene.model.geom_bodyid[data.contact.geom[:data.ncon]].tolist():
        if own in (b1, b2) and (other := body_to_obj.get(b2 if b1 == own else b1)) is not None and other != name:
            out.add(other)
    return sorted(out)


def grasped_objects(scene: Scene, data: mujoco.MjData) -> list[str]:
    return sorted(n for n, (left, right, other) in contacts(scene, data).items()
                  if left and right and not other)


def location(scene: Scene, data: mujoco.MjData, obj: ObjectInfo) -> Atom | None:
    """The ``in``/``on`` atom of a non-grasped object, or None (mid-air, stacked)."""
    centre = data.xpos[obj.body]
    low = lowest_point(scene, data, obj)
    for region in scene.regions.values():
        if region.kind == "surface":
            continue
        local = region_local(data, region, np.array([centre[0], centre[1], low]))
        hx, hy, hz = region.half
        if abs(local[0]) <= hx and abs(local[1]) <= hy and -hz - FLOOR_TOL <= local[2] <= hz - RIM_MARGIN:
            return Atom("in", (obj.name, region.name))
    best: tuple[float, str] | None = None
    for region in scene.regions.values():
        if region.kind != "surface" or not over_footprint(data, region, centre):
            continue
        top = surface_top(data, region)
        if top <= low + SUPPORT_SLACK and (best is None or top > best[0]):
            best = (top, region.name)
    if best is not None and low - best[0] <= REST_TOL:
        return Atom("on", (obj.name, best[1]))
    return None


def logical_state(scene: Scene, data: mujoco.MjData) -> frozenset[Atom]:
    """All true ground atoms (the classified logical state X_t)."""
    atoms: set[Atom] = set()
    held = set(grasped_objects(scene, data))
    for name, obj in scene.objects.items():
        if name in held:
            atoms.add(Atom("grasped", (name,)))
            continue
        loc = location(scene, data, obj)
        if loc is not None:
            atoms.add(loc)
    if not held:
        atoms.add(Atom("handempty"))
    for region in scene.regions.values():
        if region.kind == "drawer":
            atoms.add(Atom("closed" if is_closed(data, region) else "open", (region.name,)))
    return frozenset(atoms)
