"""Compose a task's MuJoCo scene from the MJCF templates in ``assets/`` (data-driven).

The scene is built from the :class:`~hwm.tasks.TaskSpec`: its ``scene`` names the fixture layout
in ``assets/scenes.yaml``; every movable object ``<class>_<k>`` is instantiated from
``assets/objects/<class>.xml`` with the task's name as its MuJoCo body name, and every region the
task names (``table``, ``cabinet_top_1``, ``drawer_1``, ``basket_1``, ``wooden_tray_1``) must be
provided by the scene's fixtures. Templates are plain MJCF with ``$name`` / ``$n`` placeholders;
composition is string substitution plus XML splicing, so the composed XML can be saved and read.
"""

from __future__ import annotations

import functools
import math
import re
import string
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
import yaml

from hwm.sim.errors import SimError
from hwm.tasks import TaskSpec, load_task

ASSETS = Path(str(resources.files("hwm.sim") / "assets"))
GRIPPER_JOINTS = ("gripper_x", "gripper_y", "gripper_z", "gripper_yaw")
GRIPPER_BODIES = ("gripper", "finger_left", "finger_right")
MAX_FINGER_OPENING = 0.11  # m between the pads (2 x the finger joint range)
FINGER_LENGTH = 0.07  # m from the fingertips (TCP) to the palm's underside
FINGER_PAD_HALF = (0.012, 0.006)  # pad half extents: across / along the closing axis
_CLASS_RE = re.compile(r"^(?P<cls>[a-z][a-z0-9_]*?)_(?P<k>\d+)$")


@dataclass(frozen=True)
class ObjectInfo:
    """A movable object: its ids in the compiled model and its shape (for layout and grasps)."""

    name: str
    cls: str
    body: int
    geom: int  # the collision geom
    qpos_adr: int  # of its free joint (x y z qw qx qy qz)
    dof_adr: int
    shape: str  # "box" or "cylinder"
    half: tuple[float, float, float]  # box half extents; cylinder (r, r, half height)

    @property
    def height(self) -> float:
        return 2 * self.half[2]

    @property
    def radius(self) -> float:
        """Radius of the footprint's bounding circle."""
        return self.half[0] if self.shape == "cylinder" else math.hypot(self.half[0], self.half[1])


@dataclass(frozen=True)
class RegionInfo:
    """A surface or container: a site box whose top face is the surface / whose volume is inside."""

    name: str
    kind: str  # "surface", "container" or "drawer"
    site: int
    body: int
    half: tuple[float, float, float]
    joint_qpos: int = -1  # drawers: qpos address of the slide joint (value = opening, m)
    joint_range: tuple[float, float] = (0.0, 0.0)
    handle_site: int = -1


@dataclass
class Scene:
    """A compiled scene: the MuJoCo model plus the ids and shapes the simulator code needs."""

    task: TaskSpec
    xml: str
    model: mujoco.MjModel
    objects: dict[str, ObjectInfo]
    regions: dict[str, RegionInfo]
    spawn: list[tuple[float, float, float, float]]
    gripper_qpos: tuple[int, ...] = ()  # x, y, z, yaw, finger_left, finger_right
    gripper_dof: tuple[int, ...] = ()
    actuators: tuple[int, ...] = ()  # x, y, z, yaw, fingers
    left_pad: int = -1
    right_pad: int = -1
    gripper_bodies: frozenset[int] = field(default_factory=frozenset)

    @property
    def name(self) -> str:
        return self.task.scene

    @functools.cached_property
    def fixture_geoms(self) -> tuple[int, ...]:
        """Static and fixture collision geoms (everything but the gripper and movable objects)."""
        movable = {o.body for o in self.objects.values()} | set(self.gripper_bodies)
        m = self.model
        return tuple(g for g in range(m.ngeom) if m.geom_bodyid[g] not in movable
                     and (m.geom_contype[g] or m.geom_conaffinity[g]))

    @functools.cached_property
    def fixture_boxes(self) -> tuple[int, ...]:
        """The box-shaped fixture geoms (all fixtures are built of boxes)."""
        return tuple(g for g in self.fixture_geoms
                     if self.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX)


@functools.cache
def scene_catalog() -> dict:
    """The parsed ``assets/scenes.yaml``."""
    return yaml.safe_load((ASSETS / "scenes.yaml").read_text())


def list_scenes() -> list[str]:
    return sorted(scene_catalog()["scenes"])


def list_object_classes() -> list[str]:
    return sorted(p.stem for p in (ASSETS / "objects").glob("*.xml"))


def object_class(name: str) -> str:
    """``butter_2`` -> ``butter``; a name without a ``_<k>`` suffix is an error."""
    m = _CLASS_RE.match(name)
    if not m:
        raise SimError(f"object name {name!r} must be <class>_<number>, e.g. butter_1")
    return m.group("cls")


def _template(path: Path, **subs: str) -> ET.Element:
    text = string.Template(path.read_text()).substitute(**subs)
    return ET.fromstring(text)


def _splice(root: ET.Element, part: ET.Element, pos: tuple[float, float, float],
            yaw: float = 0.0) -> None:
    """Move the template's top-level bodies (placed at ``pos``), contacts and assets into root."""
    world = root.find("worldbody")
    for body in part.find("worldbody") or []:
        body.set("pos", " ".join(f"{v:.6g}" for v in pos))
        if yaw:
            body.set("euler", f"0 0 {yaw:.6g}")
        world.append(body)
    for section in ("contact", "asset", "equality"):
        src = part.find(section)
        if src is None:
            continue
        dst = root.find(section)
        if dst is None:
            dst = ET.SubElement(root, section)
        dst.extend(list(src))


def compose_xml(task: TaskSpec) -> tuple[str, dict[str, str], list]:
    """The scene's MJCF text, the region kinds it provides, and its spawn rectangles."""
    catalog = scene_catalog()
    scenes = catalog["scenes"]
    if task.scene not in scenes:
        raise SimError(f"{task.name}: unknown scene {task.scene!r}; the simulator has "
                       f"{', '.join(list_scenes())}")
    conf = scenes[task.scene]
    root = ET.fromstring((ASSETS / "base.xml").read_text())
    provided: dict[str, str] = {"table": "surface"}
    for fx in conf["fixtures"]:
        cls, n = fx["class"], int(fx["n"])
        kinds = catalog["fixture_classes"][cls]
        for prefix, kind in kinds.items():
            provided[f"{prefix}_{n}"] = kind
        x, y = fx["pos"]
        _splice(root, _template(ASSETS / "fixtures" / f"{cls}.xml", n=str(n)), (x, y, 0.0),
                float(fx.get("yaw", 0.0)))
    known = list_object_classes()
    for i, (name, typ) in enumerate(sorted(task.objects.items())):
        if typ != "movable":
            continue
        cls = object_class(name)
        if cls not in known:
            raise SimError(f"{task.name}: no simulator model for object {name!r} (class {cls!r}); "
                           f"known classes: {', '.join(known)}")
        # Parking pose only (qpos0); reset places every object.
        _splice(root, _template(ASSETS / "objects" / f"{cls}.xml", name=name),
                (-0.35 + 0.09 * i, 0.52, 0.1))
    _check_regions(task, provided)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode"), provided, [tuple(r) for r in conf["spawn"]]


def _check_regions(task: TaskSpec, provided: dict[str, str]) -> None:
    compatible = {"surface": ("surface",), "container": ("container", "drawer"),
                  "drawer": ("drawer",)}
    for name, typ in sorted(task.objects.items()):
        if typ == "movable":
            continue
        if name not in provided:
            raise SimError(f"{task.name}: scene {task.scene!r} has no {typ} {name!r}; it has "
                           f"{', '.join(sorted(provided))}")
        if provided[name] not in compatible.get(typ, (typ,)):
            raise SimError(f"{task.name}: {name!r} is a {provided[name]} in scene {task.scene!r}, "
                           f"but the task declares it a {typ}")


@functools.lru_cache(maxsize=16)
def _compile(xml: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(xml)


def build_scene(task: TaskSpec | str) -> Scene:
    """Compose and compile the scene of ``task`` (a TaskSpec or a task name like ``loho/t1``)."""
    if isinstance(task, str):
        task = load_task(task)
    xml, provided, spawn = compose_xml(task)
    model = _compile(xml)

    def oid(kind: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise SimError(f"scene {task.scene!r}: no {kind.name} named {name!r} (asset bug)")
        return i

    objects: dict[str, ObjectInfo] = {}
    for name, typ in sorted(task.objects.items()):
        if typ != "movable":
            continue
        body, geom = oid(mujoco.mjtObj.mjOBJ_BODY, name), oid(mujoco.mjtObj.mjOBJ_GEOM, name)
        jnt = model.body_jntadr[body]
        gtype = model.geom_type[geom]
        size = model.geom_size[geom]
        if gtype == mujoco.mjtGeom.mjGEOM_BOX:
            shape, half = "box", (float(size[0]), float(size[1]), float(size[2]))
        elif gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
            shape, half = "cylinder", (float(size[0]), float(size[0]), float(size[1]))
        else:
            raise SimError(f"object {name!r}: collision geom must be a box or a cylinder")
        objects[name] = ObjectInfo(name, object_class(name), body, geom,
                                   int(model.jnt_qposadr[jnt]), int(model.jnt_dofadr[jnt]),
                                   shape, half)
    regions: dict[str, RegionInfo] = {}
    for name, typ in sorted(task.objects.items()):
        if typ == "movable":
            continue
        kind = provided[name]
        site = oid(mujoco.mjtObj.mjOBJ_SITE, name)
        body = int(model.site_bodyid[site])
        half = tuple(float(v) for v in model.site_size[site])
        if kind == "drawer":
            jnt = oid(mujoco.mjtObj.mjOBJ_JOINT, name)
            handle = oid(mujoco.mjtObj.mjOBJ_SITE, name.replace("drawer_", "drawer_handle_"))
            regions[name] = RegionInfo(name, kind, site, body, half, int(model.jnt_qposadr[jnt]),
                                       tuple(float(v) for v in model.jnt_range[jnt]), handle)
        else:
            regions[name] = RegionInfo(name, kind, site, body, half)
    joints = [oid(mujoco.mjtObj.mjOBJ_JOINT, j) for j in (*GRIPPER_JOINTS, "finger_left",
                                                         "finger_right")]
    acts = [oid(mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in (*GRIPPER_JOINTS, "fingers")]
    return Scene(
        task=task, xml=xml, model=model, objects=objects, regions=regions, spawn=list(spawn),
        gripper_qpos=tuple(int(model.jnt_qposadr[j]) for j in joints),
        gripper_dof=tuple(int(model.jnt_dofadr[j]) for j in joints),
        actuators=tuple(acts),
        left_pad=oid(mujoco.mjtObj.mjOBJ_GEOM, "finger_left_pad"),
        right_pad=oid(mujoco.mjtObj.mjOBJ_GEOM, "finger_right_pad"),
        gripper_bodies=frozenset(oid(mujoco.mjtObj.mjOBJ_BODY, b) for b in GRIPPER_BODIES),
    )


def yaw_of(quat: np.ndarray) -> float:
    """Yaw (rotation about world z) of a MuJoCo quaternion (w, x, y, z)."""
    w, x, y, z = quat
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def quat_yaw(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
