"""2-D footprints and clearances used by the expert to choose grasps and free placement spots.

Everything is a disc or an oriented rectangle in the table plane with a top height: the expert
asks "how far is each of these discs (fingers, held object) from every obstacle that reaches above
height z", vectorized over many candidate poses at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hwm.sim.scene import ObjectInfo, Scene

FINGER_DISC = 0.017  # radius covering a finger pad and knuckle (0.024 x 0.016 m) seen from above


@dataclass(frozen=True)
class Footprint:
    """An obstacle seen from above: a disc (hy = 0, hx = radius) or an oriented rectangle."""

    cx: float
    cy: float
    yaw: float
    hx: float
    hy: float
    top: float
    disc: bool = False

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Signed distance from points (..., 2) to this footprint (negative inside)."""
        d = pts - np.array([self.cx, self.cy])
        if self.disc:
            return np.linalg.norm(d, axis=-1) - self.hx
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lx = np.abs(d[..., 0] * c + d[..., 1] * s) - self.hx
        ly = np.abs(-d[..., 0] * s + d[..., 1] * c) - self.hy
        outside = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
        return outside + np.minimum(np.maximum(lx, ly), 0.0)


def geom_yaw(xmat: np.ndarray) -> float:
    m = xmat.reshape(3, 3)
    return math.atan2(m[1, 0], m[0, 0])


def object_footprint(data: mujoco.MjData, obj: ObjectInfo) -> Footprint:
    pos = data.geom_xpos[obj.geom]
    top = float(pos[2] + obj.half[2])  # upright objects; tipped ones are lower, which is safe
    if obj.shape == "cylinder":
        return Footprint(float(pos[0]), float(pos[1]), 0.0, obj.half[0], 0.0, top, disc=True)
    return Footprint(float(pos[0]), float(pos[1]), geom_yaw(data.geom_xmat[obj.geom]),
                     obj.half[0], obj.half[1], top)


def obstacles(scene: Scene, data: mujoco.MjData, exclude: set[str], above: float) -> list[Footprint]:
    """Footprints of everything reaching above height ``above`` except the objects ``exclude``."""
    out = []
    for name, obj in scene.objects.items():
        if name in exclude:
            continue
        fp = object_footprint(data, obj)
        if fp.top > above:
            out.append(fp)
    m = scene.model
    for g in scene.fixture_boxes:
        pos, size = data.geom_xpos[g], m.geom_size[g]
        rot = data.geom_xmat[g].reshape(3, 3)
        top = float(pos[2] + np.abs(rot[2]) @ size)
        if top <= above:
            continue
        # Axis-aligned in z (fixtures stand upright): footprint half extents from the rotation.
        out.append(Footprint(float(pos[0]), float(pos[1]), geom_yaw(data.geom_xmat[g]),
                             float(size[0]), float(size[1]), top))
    return out


def object_discs(obj: ObjectInfo) -> tuple[np.ndarray, np.ndarray]:
    """Discs covering the object's footprint in its own frame: offsets (K, 2) and radii (K,)."""
    if obj.shape == "cylinder":
        return np.zeros((1, 2)), np.array([obj.half[0]])
    hx, hy = obj.half[0], obj.half[1]
    long_x = hx >= hy
    a, b = (hx, hy) if long_x else (hy, hx)
    n = max(1, math.ceil(a / b))
    seg = a / n
    centres = np.linspace(-a + seg, a - seg, n)
    r = math.hypot(seg, b)
    offs = np.stack([centres, np.zeros(n)], 1) if long_x else np.stack([np.zeros(n), centres], 1)
    return offs, np.full(n, r)


def clearance(points: np.ndarray, radii: np.ndarray, obs: list[Footprint]) -> np.ndarray:
    """Min over discs and obstacles of (distance - radius): points (N, K, 2), radii (K,) -> (N,)."""
    best = np.full(points.shape[0], np.inf)
    for fp in obs:
        best = np.minimum(best, (fp.distance(points) - radii).min(axis=1))
    return best


def rotate(offsets: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Offsets (K, 2) rotated by each yaw (N,) -> (N, K, 2)."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x, y = offsets[None, :, 0], offsets[None, :, 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def finger_offsets(opening: float) -> np.ndarray:
    """Pad centres in the gripper frame (fingers close along the gripper's local y)."""
    d = opening / 2 + 0.006
    return np.array([[0.0, d], [0.0, -d]])
