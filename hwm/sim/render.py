"""Offscreen rendering of the scene's cameras (headless: EGL, falling back to OSMesa).

The GL backend is chosen when ``mujoco`` is first imported, so :func:`configure_gl` must run before
that; ``hwm.sim`` calls it on import. It keeps any ``MUJOCO_GL`` the user set.
"""

from __future__ import annotations

import ctypes.util
import os


def configure_gl() -> str:
    """Pick a headless GL backend (EGL if its library is present, else OSMesa) unless set."""
    os.environ.setdefault("LP_NUM_THREADS", "1")  # llvmpipe: one thread per process
    if "MUJOCO_GL" not in os.environ:
        if ctypes.util.find_library("EGL") or not ctypes.util.find_library("OSMesa"):
            os.environ["MUJOCO_GL"] = "egl"
        else:
            os.environ["MUJOCO_GL"] = "osmesa"
    if os.environ["MUJOCO_GL"] == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    return os.environ["MUJOCO_GL"]


configure_gl()

import mujoco  # noqa: E402  (after configure_gl, on purpose)
import numpy as np  # noqa: E402

from hwm.sim.errors import SimError  # noqa: E402


class CameraRenderer:
    """Renders named cameras to uint8 HWC arrays with one GL context (created lazily)."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int):
        if height < 8 or width < 8:
            raise SimError(f"image size must be at least 8 x 8 px, got {height} x {width}")
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.height, self.width = height, width
        self._model = model
        self._renderer: mujoco.Renderer | None = None

    def _ensure(self) -> mujoco.Renderer:
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self._model, self.height, self.width)
            except Exception as err:  # GL setup problems surface here, with a hint
                raise SimError(
                    f"could not create an offscreen GL context with MUJOCO_GL="
                    f"{os.environ.get('MUJOCO_GL')!r} ({err}). Install EGL (libegl1 libgl1-mesa-dri) "
                    "or OSMesa (libosmesa6) and set MUJOCO_GL=egl or MUJOCO_GL=osmesa "
                    "PYOPENGL_PLATFORM=osmesa before starting Python, or pass cameras=()."
                ) from err
        return self._renderer

    def render(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        r = self._ensure()
        r.update_scene(data, camera=camera)
        return r.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def project_points(model: mujoco.MjModel, data: mujoco.MjData, camera: str, points: np.ndarray) -> np.ndarray:
    """World points [..., 3] -> image coordinates [..., 2] of ``camera`` (pinhole, square image):
    x to the right and y downwards, both in [-1, 1] across the image (outside when out of view).

    MuJoCo cameras look along their -z axis with +y up; ``data`` must have run ``mj_forward``."""
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cam < 0:
        raise SimError(f"the scene has no camera {camera!r}")
    rot = data.cam_xmat[cam].reshape(3, 3)  # columns: the camera's x, y, z axes in the world
    local = (np.asarray(points, dtype=np.float64) - data.cam_xpos[cam]) @ rot
    depth = np.maximum(-local[..., 2], 1e-6)
    t = np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    return np.stack([local[..., 0] / depth / t, -local[..., 1] / depth / t], -1)
