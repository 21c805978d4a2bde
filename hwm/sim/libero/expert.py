"""Scripted expert for LIBERO's Panda: one motion primitive per symbolic action, and a plan runner.

The structure of the built-in expert (:mod:`hwm.sim.expert`) on LIBERO's robot: closed-loop generators of 7-D
OSC_POSE actions that read the scene every step, driven by the same symbolic actions, with each step's effect
checked in the logical state. The gripper points straight down; its yaw is the direction of the fingers'
closing axis. Object shapes come from their collision geoms (the corners of each geom's bounding box), so no
object needs a hand-written size.

- ``pick ?o ?s`` / ``take-out ?o ?c``: rise to a clear height, come above the object with the fingers across
  its narrowest side (an object wider than the open fingers, a bowl or a mug, is taken by its rim, a moka pot by
  its handle), descend, close, lift.
- ``place ?o ?s`` / ``put-in ?o ?c``: choose the spot of the LIBERO region farthest from what already stands
  there and open to the sky (a drawer is reachable only where it sticks out of its cabinet), carry the object
  above it, lower it until it is just above the floor, open, retreat upwards.
- ``close-drawer ?d``: fingers closed, in front of the drawer's front at its height, push along the slide until
  LIBERO's ``Close`` holds, back off. ``open-drawer ?d``: straddle the front's handle with the fingers along the
  slide, close them, pull it out to LIBERO's open range, release.
- ``turn-on ?s`` (LIBERO's stove): fingers closed, the fingertips beside one end of the knob's fin, then along an
  arc about the knob's axis, pushing the fin round until LIBERO's ``Turnon`` holds (the joint past 0.5 rad).

:func:`run_libero_expert` runs a plan step by step with the runner of :class:`hwm.sim.expert.ExpertRollout`
(retrying a failed grasp, marking each subtask's last frame) and returns a :class:`LiberoRolloutResult`, which
also says whether LIBERO's own ``check_success`` agrees with our logical state at the end.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from hwm.logic.core import Atom, GroundAction
from hwm.logic.primitives import DRAWER_ACTIONS, GRASP_ACTIONS, PLACE_ACTIONS, PRIMITIVES
from hwm.sim.errors import SimError
from hwm.sim.expert import ExpertRollout, RolloutResult, StepOutcome, StepRecord
from hwm.sim.libero.env import LiberoEnv
from hwm.sim.libero.state import table_geoms

Action = np.ndarray
Prim = Generator[Action, None, str]  # yields actions, returns "" or why it gave up

MAX_DPOS = 0.05  # m of end-effector motion that action 1.0 asks for (LIBERO's OSC_POSE output_max)
MAX_DROT = 0.5  # rad, likewise for rotation
MAX_OPENING = 0.078  # m between the Panda's fingers, fully open
TIP_BELOW_SITE = 0.013  # m from the grip site down to the fingertips
CLEAR_MARGIN = 0.05  # m above the highest obstacle on the way (for the fingertips / held object)
CORRIDOR = 0.06  # m either side of the path within which obstacles count for the height
GRASP_MARGIN = 0.01  # m of open fingers left around an object to come down over it (a 6.3 cm can fits)
RELEASE_GAP = 0.01  # m between the held object's bottom and the floor when releasing
WALL = 0.012  # m from a bowl's outer edge inwards to its rim, where the fingers close
LOW_REACH = 0.76  # m from the Panda's base (horizontally) beyond which it cannot bring the fingers to the table
RETRYABLE = GRASP_ACTIONS | DRAWER_ACTIONS
# Objects too wide for the fingers that are not bowls: taken by their handle, the part farthest from their origin
# (a moka pot: its octagonal body is 8 cm across, its lid a knob a rim grasp closes above).
BY_HANDLE = ("moka_pot",)
# The built-in primitives and the LIBERO domain's own (hwm/logic/assets/libero.pddl).
LIBERO_PRIMITIVES = (*PRIMITIVES, "turn-on")
KNOB_PUSH = 0.035  # m from the knob's axis, along its fin, where the fingertips push
KNOB_TURN = 1.4  # rad the fingertips sweep about the axis (LIBERO's Turnon: the joint at 0.5 rad or more)
HOME_YAW = math.pi / 2  # the yaw LIBERO's Panda starts with; grasp yaws are planned within +-pi/2 of it (modulo pi)
WRIST_MARGIN = 0.35  # rad kept from the wrist joint's limits when choosing which way round the hand turns


def wrap_half_turn(yaw: float, around: float = HOME_YAW) -> float:
    """``yaw`` modulo pi (the fingers are symmetric), within +-pi/2 of ``around``."""
    return around + (yaw - around + math.pi / 2) % math.pi - math.pi / 2


def wrap_turn(angle: float) -> float:
    """``angle`` within (-pi, pi]: the way the controller turns the hand (the short way round)."""
    return -((-angle + math.pi) % (2 * math.pi) - math.pi)


def down_orientation(yaw: float) -> np.ndarray:
    """The grip site's rotation pointing straight down with the closing axis (its x axis) at ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """Axis-angle of a rotation matrix."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(r).ravel())
    vec = np.zeros(3)
    mujoco.mju_quat2Vel(vec, quat, 1.0)
    return vec


@dataclass
class Shape:
    """An object's extent in the world now: its collision geoms' bounding-box corners."""

    points: np.ndarray  # [N, 3]

    @property
    def bottom(self) -> float:
        return float(self.points[:, 2].min())

    @property
    def top(self) -> float:
        return float(self.points[:, 2].max())

    @property
    def centre(self) -> np.ndarray:
        return (self.points[:, :2].min(0) + self.points[:, :2].max(0)) / 2

    @property
    def radius(self) -> float:
        return float(np.linalg.norm(self.points[:, :2] - self.centre, axis=1).max())

    def width(self, yaw: float) -> tuple[float, float, np.ndarray]:
        """(extent along the direction ``yaw``, extent across it, the centre of that rectangle)."""
        u = np.array([math.cos(yaw), math.sin(yaw)])
        v = np.array([-u[1], u[0]])
        pu, pv = self.points[:, :2] @ u, self.points[:, :2] @ v
        mid = u * (pu.max() + pu.min()) / 2 + v * (pv.max() + pv.min()) / 2
        return float(np.ptp(pu)), float(np.ptp(pv)), mid


class LiberoExpert:
    """Motion primitives on one :class:`LiberoEnv` (pass the unwrapped env)."""

    injected = False  # it makes no deliberate mistakes (the built-in expert's Imperfections)

    def __init__(self, env: LiberoEnv):
        self.env = env
        self.domain = env.domain
        self.model = env.sim.model._model
        self.data = env.sim.data._data
        self.site = self.model.site("gripper0_grip_site").id
        self._wrist = self.model.joint("robot0_joint7").id  # the last joint: it turns the hand about its axis
        held = env.state_reader.grasped()
        self.grip = 1.0 if held else -1.0
        self.yaw = wrap_half_turn(self._measured_yaw())
        self.held_offset = np.zeros(2)  # held object's centre minus the grip site, in xy
        self.blocked: tuple[np.ndarray, float, int] | None = None  # the last grasp plan that nothing reaches
        self._robot_bodies = {b for b in range(self.model.nbody)
                              if self.model.body(b).name.startswith(("robot0_", "gripper0_", "mount0_"))}
        # The hand (about 21 cm along the closing axis) is what hits a drawer's front or a basket's rim first: its
        # box and the open fingers' relative to the grip site, to test poses before going there.
        rs = self.data.site_xmat[self.site].reshape(3, 3)
        self._boxes = []
        for name in ("gripper0_hand_collision", "gripper0_finger1_collision", "gripper0_finger2_collision"):
            g = self.model.geom(name).id
            rot = rs.T @ self.data.geom_xmat[g].reshape(3, 3)
            pos = rs.T @ (self.data.geom_xpos[g] - self.data.site_xpos[self.site]) + rot @ self.model.geom_aabb[g, :3]
            self._boxes.append((rot, pos, self.model.geom_aabb[g, 3:] + 0.002))
        self._box_opening = self._opening()  # the fingers' boxes above are at this opening
        self._object_roots = set(self.domain.obj_body_id.values())
        table = set(table_geoms(self.domain))
        self._scenery = [g for g in range(self.model.ngeom)
                         if (self.model.geom_contype[g] or self.model.geom_conaffinity[g]) and g not in table
                         and int(self.model.geom_bodyid[g]) not in self._robot_bodies
                         and int(self.model.geom_bodyid[g]) != 0]

    # ------------------------------------------------------------------ entry point
    def execute(self, action: GroundAction, attempt: int = 0) -> Prim:
        """The primitive for one symbolic action (a generator of env actions)."""
        name = action.name
        if name in GRASP_ACTIONS:
            return self._pick(action.args[0])
        if name in PLACE_ACTIONS:
            return self._place(action.args[0], action.args[1])
        if name == "close-drawer":
            return self._close_drawer(action.args[0])
        if name == "open-drawer":
            return self._open_drawer(action.args[0])
        if name == "turn-on":
            return self._turn_on(action.args[0])
        raise SimError(f"the LIBERO expert has no primitive for action {name!r}; it knows {LIBERO_PRIMITIVES}")

    # ------------------------------------------------------------------ state
    def pos(self) -> np.ndarray:
        return self.data.site_xpos[self.site].copy()

    def _measured_yaw(self) -> float:
        r = self.data.site_xmat[self.site].reshape(3, 3)
        return math.atan2(r[1, 0], r[0, 0])

    def wrist_after(self, yaw: float, xy: np.ndarray | None = None) -> float:
        """The wrist joint's angle (rad) once the hand is turned the short way to ``yaw`` above ``xy`` (default:
        where it is). To first order the hand's yaw is the arm's azimuth about its base (joint 1) plus the
        wrist's turn about its axis, which points along the hand."""
        q = float(self.data.qpos[self.model.jnt_qposadr[self._wrist]])
        sign = 1.0 if float(self.data.xaxis[self._wrist][2]) > 0 else -1.0
        swing = 0.0
        if xy is not None:
            base, here = self.domain.robots[0].base_pos[:2], self.pos()[:2]
            swing = wrap_turn(math.atan2(xy[1] - base[1], xy[0] - base[0])
                              - math.atan2(here[1] - base[1], here[0] - base[0]))
        return q + sign * (wrap_turn(yaw - self._measured_yaw()) - swing)

    def wrist_yaw(self, yaw: float, xy: np.ndarray | None = None) -> float:
        """Of ``yaw`` and ``yaw + pi`` (the same grasp: the fingers are symmetric), the one the wrist turns to
        farthest from its limits. A grasp yaw kept near the Panda's home yaw can still be a turn of more than
        pi/2 from where the hand is, past the wrist's limit: the controller then twists the other joints to
        their limits and the arm stalls above the object."""
        low, high = self.model.jnt_range[self._wrist]
        def room(y: float) -> float:
            q = self.wrist_after(y, xy)
            return min(q - low, high - q)
        return max((yaw, yaw + math.pi), key=room)

    def shape(self, name: str) -> Shape:
        """The current extent of a LIBERO object or fixture (its collision geoms)."""
        body = self.domain.obj_body_id[name]
        return Shape(self._corners(self._geoms_below(body)))

    def _geoms_below(self, body: int) -> list[int]:
        m = self.model
        inside = {body}
        for b in range(body + 1, m.nbody):
            if int(m.body_parentid[b]) in inside:
                inside.add(b)
        return [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in inside
                and (m.geom_contype[g] or m.geom_conaffinity[g])]

    def _corners(self, geoms: list[int]) -> np.ndarray:
        m, d = self.model, self.data
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
        out = []
        for g in geoms:
            rot = d.geom_xmat[g].reshape(3, 3)
            centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            out.append(d.geom_xpos[g] + (centre + signs * half) @ rot.T)
        return np.concatenate(out)

    def obstacles(self, exclude: set[str]) -> list[Shape]:
        """Everything the gripper and a held object must pass over: LIBERO's objects and fixtures."""
        d = self.domain
        return [self.shape(n) for n in (*d.objects_dict, *d.fixtures_dict) if n not in exclude]

    def hand_hits(self, site_pos: np.ndarray, yaw: float, ignore: set[str], rise: float = 0.25,
                  opening: float = MAX_OPENING) -> int:
        """A scenery geom the hand would meet coming straight down to the grip site at ``site_pos``/``yaw`` (from
        ``rise`` above it) with the fingers ``opening`` apart, or -1. ``ignore``: objects whose geoms do not
        count (the one grasped or held). The boxes pointing down have a vertical axis, so the swept volume of
        each is the box stretched upwards by ``rise``."""
        r = down_orientation(yaw)
        shift = (opening - self._box_opening) / 2  # each finger moves this far out along the closing axis
        centres, rots, halves = self._scenery_boxes(ignore)
        if not len(centres):
            return -1
        for i, (rot, pos, half) in enumerate(self._boxes):
            offset = pos + (np.array([np.sign(pos[0]) * shift, 0.0, 0.0]) if i else 0.0)
            c, rw, h = site_pos + r @ offset, r @ rot, half.copy()
            up = int(np.argmax(np.abs(rw[2])))
            h[up] += rise / 2
            c = c + np.array([0.0, 0.0, rise / 2])
            near = np.linalg.norm(centres - c, axis=1) <= np.linalg.norm(h) + np.linalg.norm(halves, axis=1)
            for j in np.flatnonzero(near):
                if _boxes_overlap(c, rw, h, centres[j], rots[j], halves[j]):
                    return int(self._scenery_ids[j])
        return -1

    def _scenery_boxes(self, ignore: set[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World boxes (centres, rotations, half sizes) of the scenery geoms, less those of ``ignore``'s bodies."""
        skip = {self.domain.obj_body_id[n] for n in ignore}
        ids = np.array([g for g in self._scenery if int(self.model.geom_bodyid[g]) not in skip
                        and int(self.model.body_parentid[self.model.geom_bodyid[g]]) not in skip], dtype=int)
        self._scenery_ids = ids
        rots = self.data.geom_xmat[ids].reshape(-1, 3, 3)
        centres = self.data.geom_xpos[ids] + np.einsum("nij,nj->ni", rots, self.model.geom_aabb[ids, :3])
        return centres, rots, self.model.geom_aabb[ids, 3:]

    def _hand_overlaps(self, site_pos: np.ndarray, yaw: float, ignore: set[str],
                       opening: float = MAX_OPENING) -> int:
        return self.hand_hits(site_pos, yaw, ignore, rise=0.0, opening=opening)

    # ------------------------------------------------------------------ low-level motion
    def _action(self, move: np.ndarray) -> Action:
        a = np.zeros(7, dtype=np.float32)
        a[:3] = move
        r = self.data.site_xmat[self.site].reshape(3, 3)
        a[3:6] = np.clip(rotation_vector(down_orientation(self.yaw) @ r.T) / MAX_DROT, -1.0, 1.0)
        a[6] = self.grip
        return a

    def _hold(self) -> Action:
        return self._action(np.zeros(3))

    def _move(self, xyz: Sequence[float], speed: float = 1.0, tol: float = 0.005, max_steps: int = 120,
              gain: float = 1.5) -> Generator[Action]:
        """Drive the grip site to ``xyz`` (keeping the yaw ``self.yaw``) in a straight line, proportionally."""
        goal = np.asarray(xyz, dtype=float)
        for _ in range(max_steps):
            err = goal - self.pos()
            yaw_err = abs(wrap_half_turn(self._measured_yaw() - self.yaw, 0.0))
            if np.linalg.norm(err) < tol and yaw_err < 0.05:
                return
            v = gain * err / MAX_DPOS
            peak = float(np.max(np.abs(v)))
            if peak > speed:
                v *= speed / peak
            yield self._action(v)

    def _set_grip(self, command: float, min_steps: int = 4, max_steps: int = 15) -> Generator[Action]:
        """Change the finger command and wait until the fingers stop moving."""
        self.grip = command
        last = self._opening()
        for i in range(max_steps):
            yield self._hold()
            width = self._opening()
            if i + 1 >= min_steps and abs(width - last) < 3e-4:
                break
            last = width

    def _open_to(self, width: float, max_steps: int = 12) -> Generator[Action]:
        """Open the fingers until they are ``width`` apart (the command opens them a quarter of the way a step)."""
        self.grip = -1.0
        for _ in range(max_steps):
            if self._opening() >= width:
                break
            yield self._hold()
        self.grip = 0.0  # robosuite's Panda gripper holds its fingers where they are on a zero command

    def _opening(self) -> float:
        q = self.env.measured_pose()
        return float(q[6] - q[7])

    def _wait(self, steps: int) -> Generator[Action]:
        for _ in range(steps):
            yield self._hold()

    def _clear_height(self, start: np.ndarray, end: np.ndarray, exclude: set[str], hang: float) -> float:
        """Grip-site height that carries the fingertips (or the held object) over everything near the path."""
        seg = end - start
        top = 0.0
        for shp in self.obstacles(exclude):
            t = float(np.clip(np.dot(shp.centre - start, seg) / max(float(seg @ seg), 1e-9), 0.0, 1.0))
            if np.linalg.norm(start + t * seg - shp.centre) < shp.radius + CORRIDOR:
                top = max(top, shp.top)
        return top + max(hang, TIP_BELOW_SITE) + CLEAR_MARGIN

    def _transfer(self, xy: np.ndarray, held: str | None) -> Generator[Action]:
        """Rise to a clear height, then turn to ``self.yaw`` while moving above ``xy`` at that height (turning
        low, the 21 cm hand would sweep what stands beside it)."""
        here = self.pos()
        hang = here[2] - self.shape(held).bottom if held else 0.0
        exclude = {held} if held else set()
        z = max(self._clear_height(here[:2], np.asarray(xy, dtype=float), exclude, hang), here[2])
        # Rise holding the hand's yaw as it is (an equal yaw modulo pi would turn the hand half a turn here).
        goal_yaw, self.yaw = self.yaw, self._measured_yaw()
        yield from self._move((here[0], here[1], z), tol=0.02)
        self.yaw = goal_yaw
        yield from self._move((xy[0], xy[1], z), tol=0.008)

    def _descend(self, z: float) -> Generator[Action]:
        here = self.pos()
        if here[2] > z + 0.05:
            yield from self._move((here[0], here[1], z + 0.04), tol=0.01)
        yield from self._move((here[0], here[1], z), speed=0.35, tol=0.004, max_steps=80)

    def _retreat(self, up: float = 0.08) -> Generator[Action]:
        here = self.pos()
        yield from self._move((here[0], here[1], here[2] + up), speed=0.6, tol=0.01, max_steps=60)

    # ------------------------------------------------------------------ pick / take-out
    def plan_grasp(self, name: str) -> tuple[np.ndarray, float, np.ndarray | None]:
        """(grip-site xyz, yaw, approach) of a top-down grasp of ``name``: across the narrowest side that the
        hand reaches from above (approach None), else from beside (approach: where to come down), else the
        narrowest."""
        shp = self.shape(name)
        yaws = [float(y) for y in np.linspace(0.0, math.pi, 36, endpoint=False)]
        fits = [y for y in yaws if shp.width(y)[0] + GRASP_MARGIN <= MAX_OPENING]
        cands = []
        for yaw in fits:
            across, along, mid = shp.width(yaw)
            z = max(shp.bottom + TIP_BELOW_SITE + 0.003, shp.top - 0.03)
            # A long object may also be taken off its middle, where the hand clears its neighbours.
            length_dir = np.array([-math.sin(yaw), math.cos(yaw)])
            reach = max(0.0, min(0.025, along / 2 - 0.025))
            for off in sorted(np.arange(-reach, reach + 1e-9, 0.0125), key=abs):
                xy = mid + length_dir * off
                score = across + 0.004 * abs(wrap_half_turn(yaw - self.yaw, 0.0)) + 0.3 * abs(off)
                cands.append((score, np.array([xy[0], xy[1], z]), wrap_half_turn(yaw)))
        if not fits and name.rsplit("_", 1)[0] in BY_HANDLE:
            cands += self._handle_grasps(name)
        elif not fits:  # too wide for the fingers (a bowl): by the rim, the fingers along the radius
            base = self.domain.robots[0].base_pos[:2]
            for yaw in yaws:
                for out in (np.array([math.cos(yaw), math.sin(yaw)]), -np.array([math.cos(yaw), math.sin(yaw)])):
                    rim = shp.centre + out * (shp.width(yaw)[0] / 2 - WALL)
                    site = np.array([rim[0], rim[1], max(shp.bottom + TIP_BELOW_SITE + 0.006, shp.top - 0.012)])
                    # the rim nearest the robot first
                    cands.append((float(np.linalg.norm(rim - base)), site, wrap_half_turn(yaw)))
        if not cands:
            raise SimError(f"no top-down grasp of {name} fits the fingers")
        cands.sort(key=lambda c: c[0])
        self.blocked = None
        blocked = None
        for _, site, yaw in cands:
            hit = self.hand_hits(site, yaw, {name})
            if hit < 0:
                return site, yaw, None
            approach = self._slide_in(site, yaw, {name})
            if approach is not None:
                return site, yaw, approach
            blocked = blocked or (site, yaw, hit)
        # Last, let the hand brush a tray's or basket's rim (a LIBERO object that is a region of ours: it may
        # shift a little, and what is in it moves with it) rather than push the object first.
        holders = set(self.domain.objects_dict) - set(self.env.task.movables)
        for _, site, yaw in cands:
            if holders and self.hand_hits(site, yaw, {name, *holders}) < 0:
                return site, yaw, None
        # Nothing clear: the first blocked grasp, which the pick makes clear by pushing the object first. Only
        # here is `blocked` set: a clear grasp found after blocked ones needs no push.
        assert blocked is not None
        self.blocked = blocked
        return blocked[0], blocked[1], None

    def _handle_grasps(self, name: str) -> list[tuple[float, np.ndarray, float]]:
        """Grasps of an object's handle: its collision geoms more than 4 cm from its origin that lie on the side of
        the farthest one, taken across their narrowest side, 1.5 cm under their top."""
        origin = self._body_xy(name)
        parts = []
        for g in self._geoms_below(self.domain.obj_body_id[name]):
            pts = self._corners([g])
            centre = (pts[:, :2].min(0) + pts[:, :2].max(0)) / 2
            parts.append((float(np.linalg.norm(centre - origin)), centre, pts))
        far = max(parts, key=lambda p: p[0])
        side = (far[1] - origin) / max(far[0], 1e-6)
        handle = [p for p in parts if p[0] > 0.04 and (p[1] - origin) @ side > 0.7 * p[0]]
        shp = Shape(np.concatenate([p[2] for p in handle]))
        out = []
        for yaw in np.linspace(0.0, math.pi, 36, endpoint=False):
            across, _, mid = shp.width(float(yaw))
            if across + GRASP_MARGIN <= MAX_OPENING:
                z = max(shp.bottom + TIP_BELOW_SITE + 0.003, shp.top - 0.015)
                out.append((across, np.array([mid[0], mid[1], z]), wrap_half_turn(float(yaw))))
        return out

    def _slide_in(self, site: np.ndarray, yaw: float, ignore: set[str]) -> np.ndarray | None:
        """Where to come down beside a grasp that the hand cannot reach from above (under a drawer's front), to
        slide in at the grasp's height with the object between the open fingers; None if nowhere."""
        across = np.array([-math.sin(yaw), math.cos(yaw), 0.0])  # the fingers pass either side of the object
        base = self.domain.robots[0].base_pos[:2]
        for dist in np.arange(0.05, 0.151, 0.025):
            for side in (across, -across):
                start = site + side * dist
                if np.linalg.norm(start[:2] - base) > LOW_REACH or self.hand_hits(start, yaw, ignore) >= 0:
                    continue
                path = [site + side * t for t in np.arange(0.0, dist, 0.01)]
                if all(self._hand_overlaps(p, yaw, ignore) < 0 for p in path):
                    return start
        return None

    def _nudge(self, name: str) -> Prim:
        """Push ``name`` along the closing axis of its blocked grasp, away from the scenery geom the hand would
        meet (a drawer's front beside it, with a bowl on the other side), until the grasp is clear from above:
        the closed fingers behind it, the hand turned edge-on to the push."""
        assert self.blocked is not None
        site, yaw, hit = self.blocked
        axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        if (site - self.data.geom_xpos[hit]) @ axis < 0:
            axis = -axis
        for shift in np.arange(0.01, 0.081, 0.01):
            if self.hand_hits(site + axis * shift, yaw, {name}) < 0:
                break
        else:
            return f"the hand cannot reach {name} past {self.model.geom(hit).name}"
        shp = self.shape(name)
        back = float(np.min((shp.points[:, :2] - site[:2]) @ axis[:2]))
        push_yaw = wrap_half_turn(yaw + math.pi / 2)
        start = site + axis * (back - 0.019)  # the closed fingers' face 5 mm behind the object
        for tip in np.arange(0.006, min(0.02, shp.top - shp.bottom - 0.006) + 1e-9, 0.002):  # as low as clear
            start[2] = shp.bottom + TIP_BELOW_SITE + tip
            if self.hand_hits(start, push_yaw, {name}, opening=0.0) < 0:
                break
        else:
            return f"the hand cannot get behind {name} to push it clear of {self.model.geom(hit).name}"
        self.yaw = self.wrist_yaw(push_yaw, start[:2])
        yield from self._set_grip(1.0, min_steps=2, max_steps=10)
        yield from self._transfer(start[:2], None)
        yield from self._descend(start[2])
        yield from self._move(self.pos() + axis * (shift + 0.01), speed=0.3, tol=0.004, max_steps=60)
        yield from self._retreat(0.08)
        return ""

    def _pick(self, name: str) -> Prim:
        self.grip = -1.0
        target, yaw, approach = self.plan_grasp(name)
        if approach is None and self.blocked is not None:
            why = yield from self._nudge(name)
            if why:
                return why
            self.grip = -1.0
            target, yaw, approach = self.plan_grasp(name)
        self.yaw = self.wrist_yaw(yaw, target[:2])
        yield from self._set_grip(-1.0, min_steps=1, max_steps=8)
        if approach is None:
            yield from self._transfer(target[:2], None)
            target, yaw, _ = self.plan_grasp(name)  # it may have moved; aim again from above
            self.yaw = self.wrist_yaw(yaw)
            yield from self._move((target[0], target[1], self.pos()[2]), tol=0.004)
            yield from self._descend(target[2])
        else:  # down beside it, then in along the table under what is above
            yield from self._transfer(approach[:2], None)
            yield from self._descend(approach[2])
            yield from self._move(target, speed=0.3, tol=0.004, max_steps=80)
        yield from self._set_grip(1.0, min_steps=6)
        yield from self._wait(2)
        self.held_offset = self._body_xy(name) - self.pos()[:2]
        here = self.pos()
        if approach is not None:  # out the way it came, holding the object
            yield from self._move((approach[0], approach[1], here[2] + 0.01), speed=0.3, tol=0.008, max_steps=80)
            here = self.pos()
        lift = self._clear_height(here[:2], here[:2], {name}, here[2] - self.shape(name).bottom)
        yield from self._move((here[0], here[1], here[2] + 0.03), speed=0.4, tol=0.01, max_steps=40)
        yield from self._move((here[0], here[1], max(lift, here[2] + 0.08)), speed=0.8, tol=0.01)
        return ""

    # ------------------------------------------------------------------ place / put-in
    def _body_xy(self, name: str) -> np.ndarray:
        """An object's body origin in xy: what LIBERO's In/On test against a region."""
        return self.data.xpos[self.domain.obj_body_id[name], :2].copy()

    def _body_yaw(self, name: str) -> float:
        r = self.data.xmat[self.domain.obj_body_id[name]].reshape(3, 3)
        return math.atan2(r[1, 0], r[0, 0])

    def _footprint(self, points: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _footprint_of(points[:, :2], self._body_yaw(name))

    def _region(self, region: str) -> str:
        return self._region_binding(region)[1]

    def _region_binding(self, region: str) -> tuple[str, str]:
        """(LIBERO predicate, LIBERO region) behind our ``region``."""
        for ours, predicate, lib in self.env.libero_task.regions:
            if ours == region:
                return predicate, lib
        raise SimError(f"{region!r} is not a region of {self.env.task.name}; it has "
                       f"{[r for r, _, _ in self.env.libero_task.regions] + ['table']}")

    def _region_box(self, lib: str) -> tuple[np.ndarray, np.ndarray]:
        """World-axis (centre, half size) of a LIBERO site region, as LIBERO's ``in_box`` reads it.

        A LIBERO object instead of a region (LIBERO-10's ``(On ?o plate_1)``): LIBERO's ``On`` of two objects asks
        for contact and body origins less than 3 cm apart in xy, so a 1.5 cm box around the object's origin, its
        floor a little below the object's top (a plate's floor lies below its rim)."""
        if lib in self.domain.obj_body_id:
            top = self.shape(lib).top
            half = np.array([0.015, 0.015, 0.015])
            return np.array([*self._body_xy(lib), top - half[2]]), half
        sid = self.model.site(lib).id
        rot = self.data.site_xmat[sid].reshape(3, 3)
        return self.data.site_xpos[sid].copy(), np.abs(rot @ self.model.site_size[sid])

    def plan_place(self, name: str, region: str) -> tuple[np.ndarray, float, float]:
        """(grip-site xyz, yaw, clearance) to release the held ``name`` in our ``region``.

        Over a grid of the region and four turns of the held object: its body origin where LIBERO's ``In``/``On``
        will hold, every corner of it over the region's floor or a pile on it (a drawer is reachable only where
        it sticks out of its cabinet, and not over its walls), the hand and fingers clear of the scenery on the
        way down; then the spot farthest from the objects already there, then towards the edges."""
        predicate, lib = self._region_binding(region)
        centre, half = self._region_box(lib)
        held = self.shape(name)
        here = self.pos()
        drop = here[2] - held.bottom
        body_up = float(self.data.xpos[self.domain.obj_body_id[name], 2]) - held.bottom  # LIBERO tests this point
        release = min(MAX_OPENING, self._opening() + 0.02)
        rel_pts = held.points[:, :2] - here[:2]
        rel_body = self._body_xy(name) - here[:2]
        floor0 = centre[2] - half[2]
        if lib.startswith(self.env.libero_task.table + "_"):
            # A region of the table (LIBERO-10's "to the right of the plate"): LIBERO puts its site at the table's
            # offset, under the table's top; what an object lands on there is the top.
            floor0 = float(self._corners(table_geoms(self.domain))[:, 2].max())
        others = [self._footprint(self.shape(o).points, o) for o in self.env.task.movables
                  if o != name and self.shape(o).top > floor0 - 0.01]
        held_yaw = self._body_yaw(name)
        # Spots near where the region is covered from above (a drawer's part inside its cabinet) come last.
        xs = np.linspace(centre[0] - half[0], centre[0] + half[0], 9)[1:-1]
        ys = np.linspace(centre[1] - half[1], centre[1] + half[1], 9)[1:-1]
        sky = centre[2] + half[2] + 0.3

        stack = {self.domain.obj_body_id[o] for o in self.env.task.movables if o != name}

        def ground(q: np.ndarray, corner: bool = False) -> float | None:
            """What the object would rest on at q: the region's floor or an object in it (LIBERO's In takes a
            pile), None over anything else (a wall, a rim, the cabinet above a drawer). A corner of the object may
            rest a little higher, where a basket's floor curves up into its walls (LIBERO's In reads the body's
            origin only)."""
            height, body = self._ground(q, sky, name)
            if floor0 - 0.012 <= height <= floor0 + (0.05 if corner and predicate == "in" else 0.03):
                return height
            return height if body in stack else None

        def fits_height(z: float) -> bool:
            """Whether LIBERO's test holds at that height of the body: ``In`` wants it inside the box, ``On`` a
            site's ``under`` wants it a little above the surface."""
            top = centre[2] + half[2]
            if lib in self.domain.obj_body_id:  # LIBERO's On an object asks for contact, not a height
                return True
            return top - 0.005 < z < top + 0.10 if predicate == "on" else centre[2] - half[2] - 0.01 < z < top

        def on_floor(q: np.ndarray) -> bool:
            g = ground(q)
            return g is not None and g <= floor0 + 0.03

        shut = [np.array([x, y]) for x in xs for y in ys if not on_floor(np.array([x, y]))]
        best: tuple[float, np.ndarray, float] | None = None
        covered, hits = 0, {}
        low, high = self.model.jnt_range[self._wrist]
        for turn in (0.0, math.pi / 2, -math.pi / 2, math.pi):
            c, s_ = math.cos(turn), math.sin(turn)
            rot = np.array([[c, -s_], [s_, c]])
            body_off, pts_off = rot @ rel_body, rel_pts @ rot.T
            # The hand turns by exactly `turn` (not by a yaw equal modulo pi: the held object turns with it), and
            # not past the wrist's limits.
            yaw = self.yaw + turn
            if turn and not low + WRIST_MARGIN < self.wrist_after(yaw, centre[:2]) < high - WRIST_MARGIN:
                continue
            for x in xs:
                for y in ys:
                    body = np.array([x, y])
                    site_xy = body - body_off
                    corners = [site_xy + q for q in pts_off[:: max(1, len(pts_off) // 16)]]
                    rests = [ground(body)] + [ground(q, corner=True) for q in corners]
                    if any(r is None for r in rests) or not fits_height(max(rests) + body_up):
                        covered += 1
                        continue
                    floor = max(rests)
                    # As low as the hand and fingers allow: a drawer's walls may hold the hand a little higher, a
                    # deep basket's rim (narrower than the 21 cm hand) a little more: the object drops in.
                    for lift in np.arange(0.0, 0.081, 0.005):
                        site = np.array([site_xy[0], site_xy[1], floor + RELEASE_GAP + drop + lift])
                        hit = self.hand_hits(site, yaw, {name}, rise=0.15, opening=release)
                        if hit < 0:
                            break
                    if hit >= 0:
                        hit_name = self.model.geom(hit).name
                        hits[hit_name] = hits.get(hit_name, 0) + 1
                        continue
                    mine_fp = _footprint_of(site_xy + pts_off, held_yaw + turn)
                    clear = min([_separation(mine_fp, o) for o in others], default=0.2)
                    open_margin = min([float(np.linalg.norm(body - q)) for q in shut], default=0.1)
                    # Towards the edges, so that the objects still to come find room (as the built-in expert packs).
                    if floor > floor0 + 0.03:
                        clear = 0.0  # on a pile: it touches what it lies on
                    score = (min(clear, 0.03) + 0.5 * min(open_margin, 0.06) + 0.05 * float(np.linalg.norm(
                        body - centre[:2])) - 0.01 * abs(turn) - 0.5 * lift - 1.0 * (floor - floor0))
                    if best is None or score > best[0]:
                        best = (score, site, yaw)
        if best is None:
            worst = ", ".join(f"{n} {k}" for n, k in sorted(hits.items(), key=lambda kv: -kv[1])[:3])
            raise SimError(f"no spot of {lib} takes {name}: {covered} not over its open floor, the hand would hit "
                           f"{worst or 'nothing'}")
        return best[1], best[2], best[0]

    def _place(self, name: str, region: str) -> Prim:
        if region == "table":
            spot = self._table_spot(name) - self.held_offset
            floor = float(self.domain.workspace_offset[2])
            site = np.array([spot[0], spot[1], floor + RELEASE_GAP + self.pos()[2] - self.shape(name).bottom])
        else:
            try:
                site, self.yaw, _ = self.plan_place(name, region)
                yield from self._transfer(site[:2], name)
                site, self.yaw, _ = self.plan_place(name, region)  # from above: the scene may have moved
            except SimError as err:
                return str(err)
        if region == "table":
            yield from self._transfer(site[:2], name)
        yield from self._move((site[0], site[1], self.pos()[2]), tol=0.005)
        yield from self._descend(site[2])
        # Open only a little: wide open, the fingers would sweep what stands beside the object.
        yield from self._open_to(min(MAX_OPENING, self._opening() + 0.02))
        yield from self._wait(3)
        yield from self._retreat(0.1)
        return ""

    def _floor_below(self, xy: np.ndarray, z_top: float, held: str) -> float:
        """Height of the first surface below (xy, z_top) other than the robot and the held object."""
        return self._ground(xy, z_top, held)[0]

    def _ground(self, xy: np.ndarray, z_top: float, held: str) -> tuple[float, int]:
        """(height, root body) of the first surface below (xy, z_top) other than the robot and the held object."""
        geom = np.array([-1], dtype=np.int32)
        skip = self._robot_bodies | {self.domain.obj_body_id[held]}
        pnt = np.array([xy[0], xy[1], z_top])
        while True:
            dist = mujoco.mj_ray(self.model, self.data, pnt, np.array([0.0, 0.0, -1.0]), None, 1, -1, geom)
            if geom[0] < 0 or dist < 0:
                return float(self.domain.workspace_offset[2]), 0
            hit = pnt[2] - dist
            body = int(self.model.geom_bodyid[geom[0]])
            root = body if body in self._object_roots else int(self.model.body_parentid[body])
            if body not in skip and root not in skip:
                return float(hit), root
            pnt = np.array([xy[0], xy[1], hit - 1e-4])

    def _table_spot(self, name: str) -> np.ndarray:
        """A free spot on the table near the object's starting side (the farthest from everything)."""
        here = self.pos()[:2] + self.held_offset
        others = self.obstacles({name})
        best, spot = -1.0, here
        for dx in np.linspace(-0.15, 0.15, 7):
            for dy in np.linspace(-0.15, 0.15, 7):
                p = here + np.array([dx, dy])
                clear = min(float(np.linalg.norm(p - o.centre)) - o.radius for o in others)
                if clear > best:
                    best, spot = clear, p
        return spot

    # ------------------------------------------------------------------ drawers
    def _drawer(self, drawer: str) -> tuple[str, int, np.ndarray]:
        """(LIBERO region, slide joint id, world direction in which the drawer opens)."""
        lib = dict(self.env.libero_task.drawers).get(drawer)
        if lib is None:
            raise SimError(f"{drawer!r} is not a drawer of {self.env.task.name}")
        joint = self.model.joint(self.domain.object_sites_dict[lib].joints[0])
        parent = int(self.model.body_parentid[joint.bodyid[0]])
        axis = self.data.xmat[parent].reshape(3, 3) @ self.model.jnt_axis[joint.id]
        # LIBERO's cabinets open towards negative joint positions.
        return lib, int(joint.id), -axis / np.linalg.norm(axis)

    def _front(self, joint: int, out: np.ndarray) -> np.ndarray:
        """The drawer's front-most point (its handle) along ``out``."""
        pts = self._corners(self._geoms_below(int(self.model.jnt_bodyid[joint])))
        k = int(np.argmax(pts @ out))
        front = pts[k].copy()
        near = pts[pts @ out > pts[k] @ out - 0.01]
        front[:2] = near[:, :2].mean(0)
        front[2] = float(near[:, 2].mean())
        return front

    def _close_drawer(self, drawer: str) -> Prim:
        lib, joint, out = self._drawer(drawer)
        self.grip = 1.0
        front = self._front(joint, out)
        start = front + out * 0.05
        self.yaw = self.wrist_yaw(math.atan2(out[1], out[0]) + math.pi / 2, start[:2])  # fingers face the front
        yield from self._transfer(start[:2], None)
        yield from self._descend(front[2])
        opening = -float(self.data.qpos[self.model.jnt_qposadr[joint]])
        goal = self.pos() - out * (0.05 + opening + 0.02)
        for _ in range(3):
            yield from self._move(goal, speed=0.5, tol=0.006, max_steps=60)
            if self.domain._eval_predicate(["close", lib]):
                break
            goal = goal - out * 0.01
        yield from self._wait(3)
        back = self.pos() + out * 0.06
        yield from self._move(back, speed=0.6, tol=0.01, max_steps=40)
        yield from self._retreat(0.06)
        return ""

    def _open_drawer(self, drawer: str) -> Prim:
        _, joint, out = self._drawer(drawer)
        self.grip = -1.0
        front = self._front(joint, out)
        self.yaw = self.wrist_yaw(math.atan2(out[1], out[0]), front[:2])  # the fingers close along the slide
        yield from self._transfer(front[:2] - out * 0.005, None)
        yield from self._descend(front[2])
        yield from self._set_grip(1.0, min_steps=6)
        adr = self.model.jnt_qposadr[joint]
        pull = 0.15 + float(self.data.qpos[adr])
        yield from self._move(self.pos() + out * pull, speed=0.4, tol=0.006, max_steps=80)
        yield from self._set_grip(-1.0, min_steps=4, max_steps=10)
        yield from self._retreat(0.08)
        return ""


    # ------------------------------------------------------------------ switches
    def _knob(self, stove: str) -> tuple[str, int, int]:
        """(LIBERO object, hinge joint id, the knob's body id) of our stove's switch."""
        lib = dict(self.env.libero_task.switches).get(stove)
        if lib is None:
            raise SimError(f"{stove!r} is not a stove of {self.env.task.name}")
        joint = self.model.joint(self.domain.get_object(lib).joints[0])
        return lib, int(joint.id), int(joint.bodyid[0])

    def _turn_on(self, stove: str) -> Prim:
        lib, joint, body = self._knob(stove)
        axis_xy = self.data.xanchor[joint][:2].copy()
        fin = self.data.xmat[body].reshape(3, 3)[:2, 1]  # the fin lies along the knob body's y axis
        fin = fin / np.linalg.norm(fin)
        # The fin: the knob's geoms that stand up from its flat base (at least 2 cm tall).
        parts = [self._corners([g]) for g in self._geoms_below(body)]
        fin_pts = np.concatenate([p for p in parts if np.ptp(p[:, 2]) > 0.02])
        half = float(np.max(np.abs((fin_pts[:, :2] - axis_xy) @ np.array([-fin[1], fin[0]]))))
        top = float(fin_pts[:, 2].max())
        # The fingertips start beside the fin (a finger's half-width plus a gap off its face), on the side that
        # a positive turn pushes, and sweep an arc about the axis; of the fin's two ends, the one nearer the
        # robot's base.
        base = self.data.xpos[self.model.body("robot0_base").id][:2]
        side = half + 0.025  # the closed fingers are about 2 cm across
        radius = math.hypot(KNOB_PUSH, side)
        starts = []
        for end in (fin, -fin):
            angle = math.atan2(end[1], end[0]) - math.atan2(side, KNOB_PUSH)
            xy = axis_xy + radius * np.array([math.cos(angle), math.sin(angle)])
            starts.append((float(np.linalg.norm(xy - base)), angle, xy))
        _, angle, xy = min(starts, key=lambda s: s[0])
        self.grip = 1.0
        self.yaw = self.wrist_yaw(angle + math.pi / 2, xy)  # the closed fingers' broad side faces along the arc
        z = top - 0.015 + TIP_BELOW_SITE  # fingertips below the fin's top, above the knob's base
        yield from self._transfer(xy, None)
        yield from self._descend(z)
        for k in range(1, 15):
            if self.domain._eval_predicate(["turnon", lib]):
                break
            a = angle + KNOB_TURN * k / 14
            here = axis_xy + radius * np.array([math.cos(a), math.sin(a)])
            yield from self._move((here[0], here[1], z), speed=0.4, tol=0.006, max_steps=30)
        yield from self._wait(3)
        yield from self._retreat(0.08)
        return "" if self.domain._eval_predicate(["turnon", lib]) else "the knob did not turn far enough"


def _footprint_of(points: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rectangle (centre, axes as columns, half sizes) around xy ``points`` with its sides at ``yaw``."""
    axes = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    local = points @ axes
    lo, hi = local.min(0), local.max(0)
    return axes @ ((lo + hi) / 2), axes, (hi - lo) / 2


def _separation(a: tuple[np.ndarray, np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray, np.ndarray]) -> float:
    """A lower bound of the gap between two rectangles (negative: they overlap by about that much)."""
    d = b[0] - a[0]
    best = -math.inf
    for axis in (*a[1].T, *b[1].T):
        gap = abs(d @ axis) - np.abs(a[1].T @ axis) @ a[2] - np.abs(b[1].T @ axis) @ b[2]
        best = max(best, float(gap))
    return best


def _boxes_overlap(c1: np.ndarray, r1: np.ndarray, h1: np.ndarray, c2: np.ndarray, r2: np.ndarray,
                   h2: np.ndarray) -> bool:
    """Whether two oriented boxes (centre, rotation whose columns are the box axes, half sizes) overlap
    (the separating-axis test)."""
    d = c2 - c1
    axes = [r1[:, i] for i in range(3)] + [r2[:, i] for i in range(3)]
    axes += [np.cross(r1[:, i], r2[:, j]) for i in range(3) for j in range(3)]
    for a in axes:
        n = float(np.linalg.norm(a))
        if n < 1e-9:
            continue
        a = a / n
        if abs(d @ a) > np.abs(r1.T @ a) @ h1 + np.abs(r2.T @ a) @ h2:
            return False
    return True


# ---------------------------------------------------------------------- the plan runner
@dataclass
class LiberoRolloutResult(RolloutResult):
    """:class:`hwm.sim.expert.RolloutResult` plus LIBERO's own verdict at the end."""

    libero_success: bool = False
    goal: frozenset[Atom] = frozenset()

    @property
    def agrees(self) -> bool:
        """Whether our goal check and LIBERO's ``check_success`` say the same at the end."""
        return self.libero_success == (self.goal <= self.final_state)

    def summary(self) -> str:
        return super().summary() + ("" if self.agrees else f" (LIBERO says {self.libero_success})")


class LiberoExpertRollout(ExpertRollout):
    """Run ``plan`` with the LIBERO expert; iterate for per-step records, then read ``result``.

    The plan runner of :class:`hwm.sim.expert.ExpertRollout` (retries, keyframes, effect checks) with the LIBERO
    expert's primitives and LIBERO's verdict in the result. ``plan``: ground actions, or None for the task's
    reference plan. ``reset=False`` continues from the env's current state; ``options`` go to ``reset`` (e.g.
    ``{"init_state": x}``)."""

    def __init__(self, env: gym.Env, plan: Sequence[GroundAction] | None = None, *, seed: int | None = None,
                 max_attempts: int = 3, reset: bool = True, options: dict[str, Any] | None = None,
                 on_subtask: Callable[[StepOutcome], None] | None = None):
        super().__init__(env, plan, seed=seed, max_attempts=max_attempts, reset=reset, on_subtask=on_subtask,
                         options=options)

    def check_env(self) -> None:
        if not isinstance(self.unwrapped, LiberoEnv):
            raise SimError("LiberoExpertRollout needs an hwm/Libero-v0 environment")

    def make_expert(self) -> LiberoExpert:
        return LiberoExpert(self.unwrapped)

    def make_result(self, info: dict[str, Any], **fields: Any) -> LiberoRolloutResult:
        return LiberoRolloutResult(**fields, libero_success=bool(info["libero.success"]), goal=self.unwrapped.task.goal)


def run_libero_expert(env: gym.Env, plan: Sequence[GroundAction] | None = None, *, seed: int | None = None,
                      on_step: Callable[[StepRecord], None] | None = None, max_attempts: int = 3,
                      reset: bool = True, options: dict[str, Any] | None = None,
                      on_subtask: Callable[[StepOutcome], None] | None = None) -> LiberoRolloutResult:
    """Run the LIBERO expert through ``plan`` (default: the task's reference plan) and return the result."""
    rollout = LiberoExpertRollout(env, plan, seed=seed, max_attempts=max_attempts, reset=reset, options=options,
                                  on_subtask=on_subtask)
    for rec in rollout:
        if on_step is not None:
            on_step(rec)
    assert rollout.result is not None
    return rollout.result
