"""Randomized initial layouts from a seed: object poses consistent with the task's init atoms.

Objects on the table start in the scene's spawn rectangles (clear of the fixtures), honouring the
task's ``layout`` hints (front = small x, back = large x, left = large y, right = small y, centre),
with random yaw and at least ``TABLE_GAP`` between footprints (and >= 10 cm between centres, so
the fingers never land on a neighbour). Objects ``on`` another surface or ``in`` a container are
placed inside its footprint; in an open drawer they go to the part that is out of the cabinet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hwm.logic.core import Atom
from hwm.sim.errors import SimError
from hwm.sim.predicates import region_local, surface_top
from hwm.sim.scene import ObjectInfo, RegionInfo, Scene, quat_yaw

DRAWER_OPEN = 0.16  # m, the opening of a drawer that starts open (and that the expert pulls to)
TABLE_GAP = 0.05  # m between footprints' bounding circles on the table
INSIDE_GAP = 0.02  # m between footprints in a container or on a tray
MIN_CENTRE_DIST = 0.10
HOME = (-0.08, -0.10, 0.32)  # gripper TCP at reset (plus a small random offset)
HOME_JITTER = 0.02
# x of the cabinet's front face in the cabinet's own frame (assets/fixtures/cabinet.xml): only the
# part of an open drawer in front of it can be reached from above.
CABINET_FRONT = -0.12


@dataclass(frozen=True)
class Layout:
    objects: dict[str, tuple[float, float, float, float]]  # name -> x, y, z (centre), yaw
    drawers: dict[str, float]  # name -> opening (m)
    gripper: tuple[float, float, float, float, float]  # x, y, z, yaw, finger opening


def _where(task_init: frozenset[Atom], name: str) -> tuple[str, str]:
    for a in task_init:
        if a.predicate in ("on", "in") and a.args[0] == name:
            return a.predicate, a.args[1]
        if a.predicate == "grasped" and a.args[0] == name:
            raise SimError(f"initial state (grasped {name}) is not supported: start with the "
                           "object on a surface or in a container")
    raise SimError(f"the initial state does not say where {name!r} is (need an on/in atom)")


def _hint_ok(hint: str | None, x: float, y: float, rect_union: tuple[float, ...]) -> bool:
    if hint is None:
        return True
    x0, x1, y0, y1 = rect_union
    xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
    return {
        "front": x < xm - 0.03, "back": x > xm + 0.03, "left": y > ym + 0.03,
        "right": y < ym - 0.03, "center": abs(x - xm) < 0.12 and abs(y - ym) < 0.12,
    }[hint]


def sample_layout(scene: Scene, data: mujoco.MjData, rng: np.random.Generator,
                  tries: int = 50) -> Layout:
    """A random layout consistent with the task's initial state; ``data`` is used for kinematics."""
    task = scene.task
    model = scene.model
    drawers = {}
    for name, region in scene.regions.items():
        if region.kind != "drawer":
            continue
        is_open = Atom("open", (name,)) in task.init
        drawers[name] = DRAWER_OPEN if is_open else 0.0
        data.qpos[region.joint_qpos] = drawers[name]
    mujoco.mj_kinematics(model, data)
    where = {name: _where(task.init, name) for name in scene.objects}
    hints = task.layout
    union = (min(r[0] for r in scene.spawn), max(r[1] for r in scene.spawn),
             min(r[2] for r in scene.spawn), max(r[3] for r in scene.spawn))
    areas = np.array([(r[1] - r[0]) * (r[3] - r[2]) for r in scene.spawn])
    # Most constrained first: objects inside regions, then hinted table objects, then the rest.
    order = sorted(scene.objects, key=lambda n: (where[n][1] == "table", n not in hints, n))
    for _ in range(tries):
        placed: dict[str, tuple[float, float, float, float]] = {}
        ok = True
        for name in order:
            obj = scene.objects[name]
            pred, region_name = where[name]
            region = scene.regions.get(region_name)
            if region is None:
                raise SimError(f"{name!r} starts {pred} {region_name!r}, which is not in the scene")
            pose = _sample_one(scene, data, rng, obj, region, placed, hints.get(name), union,
                               areas, drawers.get(region_name, 0.0))
            if pose is None:
                ok = False
                break
            placed[name] = pose
        if ok:
            jitter = rng.uniform(-HOME_JITTER, HOME_JITTER, size=2)
            gripper = (HOME[0] + jitter[0], HOME[1] + jitter[1], HOME[2], 0.0, 0.1)
            return Layout(placed, drawers, gripper)
    raise SimError(f"{task.name}: could not place the objects without overlaps in {tries} tries")


def _sample_one(scene: Scene, data: mujoco.MjData, rng: np.random.Generator, obj: ObjectInfo,
                region: RegionInfo, placed: dict, hint: str | None, union: tuple,
                areas: np.ndarray, opening: float, attempts: int = 300):
    site_pos = data.site_xpos[region.site].copy()
    site_rot = data.site_xmat[region.site].reshape(3, 3).copy()
    on_table = region.name == "table"
    gap = TABLE_GAP if on_table else INSIDE_GAP
    # Surfaces: the site's top face; containers: the inside's floor (the site's bottom face).
    floor = float(site_pos[2] - region.half[2])
    base_z = surface_top(data, region) if region.kind == "surface" else floor
    margin = obj.radius + 0.012
    hx, hy = region.half[0] - margin, region.half[1] - margin
    x_hi_local = hx
    if region.kind == "drawer" and opening > 0.05:
        # Only the part out of the cabinet is reachable from above.
        x_hi_local = min(hx, _cabinet_front_local_x(scene, data, region) - margin)
    for _ in range(attempts):
        if on_table:
            r = scene.spawn[rng.choice(len(scene.spawn), p=areas / areas.sum())]
            x, y = rng.uniform(r[0], r[1]), rng.uniform(r[2], r[3])
            if not _hint_ok(hint, x, y, union):
                continue
        else:
            if hx <= 0 or hy <= 0 or x_hi_local <= -hx:
                return None
            lx, ly = rng.uniform(-hx, x_hi_local), rng.uniform(-hy, hy)
            p = site_pos + site_rot @ np.array([lx, ly, 0.0])
            x, y = float(p[0]), float(p[1])
        clear = True
        for other_name, (ox, oy, _, _) in placed.items():
            other = scene.objects[other_name]
            d = math.hypot(x - ox, y - oy)
            if d < max(MIN_CENTRE_DIST if on_table else 0.0, obj.radius + other.radius + gap):
                clear = False
                break
        if clear:
            yaw = float(rng.uniform(-math.pi, math.pi))
            return (float(x), float(y), base_z + obj.half[2] + 0.0005, yaw)
    return None


def _cabinet_front_local_x(scene: Scene, data: mujoco.MjData, drawer: RegionInfo) -> float:
    """The cabinet's front face as an x coordinate in the drawer site's frame."""
    parent = scene.model.body_parentid[drawer.body]
    front = data.xpos[parent] + data.xmat[parent].reshape(3, 3) @ np.array([CABINET_FRONT, 0, 0])
    return float(region_local(data, drawer, front)[0])


def apply_layout(scene: Scene, data: mujoco.MjData, layout: Layout) -> None:
    """Write a layout into ``data.qpos`` (velocities zeroed) and set the servo targets to it."""
    data.qvel[:] = 0.0
    for name, (x, y, z, yaw) in layout.objects.items():
        obj = scene.objects[name]
        data.qpos[obj.qpos_adr:obj.qpos_adr + 3] = (x, y, z)
        data.qpos[obj.qpos_adr + 3:obj.qpos_adr + 7] = quat_yaw(yaw)
    for name, opening in layout.drawers.items():
        data.qpos[scene.regions[name].joint_qpos] = opening
    gx, gy, gz, gyaw, width = layout.gripper
    q = scene.gripper_qpos
    data.qpos[q[0]], data.qpos[q[1]], data.qpos[q[2]], data.qpos[q[3]] = gx, gy, gz, gyaw
    data.qpos[q[4]] = data.qpos[q[5]] = width / 2
    a = scene.actuators
    data.ctrl[a[0]], data.ctrl[a[1]], data.ctrl[a[2]], data.ctrl[a[3]] = gx, gy, gz, gyaw
    data.ctrl[a[4]] = width / 2
    mujoco.mj_forward(scene.model, data)


__all__ = ["DRAWER_OPEN", "Layout", "apply_layout", "region_local", "sample_layout"]
