"""The gymnasium environment ``hwm/Tabletop-v0``: a floating gripper on a tabletop task.

Control at 20 Hz (25 physics substeps of 2 ms). The action is a float32 vector in [-1, 1]^5::

    [dx, dy, dz, dyaw, grip]

``dx, dy, dz`` move the commanded tool-centre point (TCP, between the fingertips) by up to
``MAX_DPOS`` = 2 cm per step, ``dyaw`` turns it by up to ``MAX_DYAW`` = 0.15 rad per step; the
commanded pose is clamped to the workspace ``WORKSPACE`` and to within ``WINDUP`` of the measured
pose (so a blocked gripper does not build up force). ``grip`` is absolute: -1 = fully open
(11 cm between the pads), +1 = closed (squeezes whatever is between the pads with <= 10 N);
values in between set the opening linearly. Out-of-range values are clipped to [-1, 1]; NaN or
infinite values raise :class:`~hwm.sim.SimError`.

Observation (a Dict): ``observation.images.agentview`` and ``observation.images.wrist`` (uint8
HWC, ``image_size``; only the cameras listed in ``cameras``) and ``observation.state`` = q =
(TCP x, y, z [m], yaw [rad], finger opening [m]) as float32.

``info``: ``logic.state`` (frozenset of Atom, the classified logical state), ``logic.state_text``
(its canonical text), ``success`` (all goal atoms hold), ``q_score`` (Q-Score of the states so far
against the reference plan), ``subgoals_done`` (per reference step), ``task``, ``step``.
Reward is 1.0 on a step where the goal holds, else 0.0; the episode terminates on success (unless
``terminate_on_success=False``) and truncates after ``max_steps``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from hwm.logic.codec import format_state
from hwm.logic.core import Atom, GroundAction
from hwm.logic.metrics import q_score
from hwm.sim.errors import SimError
from hwm.sim.layout import Layout, apply_layout, sample_layout
from hwm.sim.predicates import logical_state
from hwm.sim.render import CameraRenderer
from hwm.sim.scene import MAX_FINGER_OPENING, Scene, build_scene, quat_yaw
from hwm.tasks import TaskSpec, load_task

CONTROL_HZ = 20
SUBSTEPS = 25  # x 2 ms = 50 ms per control step
MAX_DPOS = 0.02  # m per control step (0.4 m/s)
MAX_DYAW = 0.15  # rad per control step
WORKSPACE = np.array([[-0.38, 0.38], [-0.48, 0.48], [0.0, 0.50], [-math.pi, math.pi]])
WINDUP = np.array([0.05, 0.05, 0.05, 0.5])
COMMAND_STEP = np.array([MAX_DPOS, MAX_DPOS, MAX_DPOS, MAX_DYAW])  # what action +-1 moves the command by
CAMERAS = ("agentview", "wrist")
# Bounds of q (joint ranges plus slack for soft-constraint violations).
STATE_LOW = np.array([-0.5, -0.6, -0.05, -3.5, -0.01], dtype=np.float32)
STATE_HIGH = np.array([0.5, 0.6, 0.6, 3.5, 0.12], dtype=np.float32)
STATE_KEY = "observation.state"
SETTLE_STEPS = 40  # physics steps after placing the objects at reset
RESET_TRIES = 5
STEPS_PER_PLAN_STEP = 250  # default episode limit = this x reference plan length


def image_key(camera: str) -> str:
    return f"observation.images.{camera}"


def advance_command(command: np.ndarray, measured: np.ndarray, action: np.ndarray) -> np.ndarray:
    """The commanded (x, y, z, yaw) after one action, the rule :meth:`TabletopEnv.step` applies: moved by
    the clipped action, kept within ``WINDUP`` of the measured pose and inside the workspace.

    The command leads the measured pose by up to ``WINDUP`` while the gripper moves (the controller lags),
    and nothing in an observation shows by how much; a policy can track it from its own actions."""
    a = np.clip(np.asarray(action, dtype=np.float64)[:4], -1.0, 1.0)
    m = np.asarray(measured, dtype=np.float64)[:4]
    tgt = np.clip(np.asarray(command, dtype=np.float64)[:4] + a * COMMAND_STEP, m - WINDUP, m + WINDUP)
    return np.clip(tgt, WORKSPACE[:, 0], WORKSPACE[:, 1])


def command_leads(q: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """[T, 4]: the commanded pose's lead over the measured one, (command - q)[:4], before each of T recorded
    actions, replayed from the first frame (where the command is taken to be at the measured pose: true
    after a reset; a recording that starts mid-motion is off until the windup clamp catches up)."""
    q = np.asarray(q, dtype=np.float64)
    out = np.zeros((len(q), 4))
    cmd = q[0, :4].copy()
    for t in range(len(q)):
        out[t] = cmd - q[t, :4]
        cmd = advance_command(cmd, q[t], actions[t])
    return out


class TabletopEnv(gym.Env):
    """A LoHo/short task in the built-in MuJoCo scene (see the module docstring for spaces)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}
    backend: ClassVar[str] = "builtin"  # hwm.sim.backends.backend_of

    def __init__(
        self,
        task: str | TaskSpec = "loho/t1",
        image_size: int | tuple[int, int] = 128,
        cameras: tuple[str, ...] | list[str] = CAMERAS,
        max_steps: int | None = None,
        render_mode: str | None = None,
        terminate_on_success: bool = True,
        reference_plan: list[GroundAction] | None = None,
    ):
        self.task = load_task(task) if isinstance(task, str) else task
        self.scene: Scene = build_scene(self.task)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        h, w = (image_size, image_size) if isinstance(image_size, int) else tuple(image_size)
        self.image_size = (int(h), int(w))
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise SimError(f"unknown camera(s) {unknown}; choose from {CAMERAS}")
        self.cameras = tuple(cameras)
        if render_mode not in (None, "rgb_array"):
            raise SimError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.terminate_on_success = terminate_on_success
        problem = self.task.problem()
        if reference_plan is None:
            reference_plan = self.task.plan_actions(problem)
        self.reference_plan = list(reference_plan)
        self.max_steps = max_steps or STEPS_PER_PLAN_STEP * max(1, len(self.reference_plan))
        spaces: dict[str, gym.Space] = {
            image_key(c): gym.spaces.Box(0, 255, (*self.image_size, 3), np.uint8)
            for c in self.cameras
        }
        spaces[STATE_KEY] = gym.spaces.Box(STATE_LOW, STATE_HIGH, (5,), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
        self._renderer: CameraRenderer | None = None
        self.target = np.zeros(5)  # commanded x, y, z, yaw, finger opening
        self.t = 0
        self.layout: Layout | None = None
        self._states: list[frozenset[Atom]] = []  # consecutive duplicates dropped (same Q-Score)
        self._state: frozenset[Atom] = frozenset()
        self._q_cache: tuple[int, Any] | None = None

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        # A layout whose settled scene does not classify as the task's initial state (never seen,
        # but physics may surprise) is redrawn from the same random stream: still deterministic.
        for _ in range(RESET_TRIES):
            mujoco.mj_resetData(self.model, self.data)
            self.layout = sample_layout(self.scene, self.data, self.np_random)
            apply_layout(self.scene, self.data, self.layout)
            self.target = np.array(self.layout.gripper, dtype=float)
            mujoco.mj_step(self.model, self.data, nstep=SETTLE_STEPS)
            self._state = logical_state(self.scene, self.data)
            if self._state == self.task.init:
                break
        else:
            raise SimError(
                f"{self.task.name}: the reset scene classifies as {format_state(self._state)}, "
                f"not the task's initial state {format_state(self.task.init)} (seed {seed})"
            )
        self.t = 0
        self._states = [self._state]
        self._q_cache = None
        return self._observation(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (5,):
            raise SimError(f"action must have shape (5,) = [dx, dy, dz, dyaw, grip], got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = [i for i in range(5) if not np.isfinite(a[i])]
            raise SimError(f"action has NaN/inf at index {bad}: {a.tolist()}")
        a = np.clip(a, -1.0, 1.0)
        self.target[:4] = advance_command(self.target[:4], self.measured_pose(), a)
        self.target[4] = (1.0 - a[4]) / 2 * MAX_FINGER_OPENING
        ctrl = self.data.ctrl
        act = self.scene.actuators
        for i in range(4):
            ctrl[act[i]] = self.target[i]
        ctrl[act[4]] = self.target[4] / 2
        mujoco.mj_step(self.model, self.data, nstep=SUBSTEPS)
        self.t += 1
        self._state = logical_state(self.scene, self.data)
        if self._state != self._states[-1]:
            self._states.append(self._state)
        success = self.task.goal <= self._state
        terminated = bool(success and self.terminate_on_success)
        truncated = bool(self.t >= self.max_steps and not terminated)
        return self._observation(), float(success), terminated, truncated, self._info()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.render_camera("agentview")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ helpers
    def measured_pose(self) -> np.ndarray:
        """q: TCP x, y, z, yaw and finger opening (m), from the joint positions."""
        q = self.data.qpos
        g = self.scene.gripper_qpos
        return np.array([q[g[0]], q[g[1]], q[g[2]], q[g[3]], q[g[4]] + q[g[5]]])

    def entity_position(self, name: str) -> np.ndarray:
        """World xyz of a named entity: an object's centre, a drawer's handle, a region's site centre.

        Recorded per frame as the subtask's target (``logic.target_position``), the supervision of
        the policies' grounding head."""
        obj = self.scene.objects.get(name)
        if obj is not None:
            return self.data.xpos[obj.body].copy()
        region = self.scene.regions.get(name)
        if region is None:
            raise SimError(f"unknown entity {name!r}; the scene has objects {sorted(self.scene.objects)} "
                           f"and regions {sorted(self.scene.regions)}")
        site = region.handle_site if region.handle_site >= 0 else region.site
        return self.data.site_xpos[site].copy()

    @property
    def logical_state(self) -> frozenset[Atom]:
        return self._state

    # Constructed states (tests, scripted scenarios): each setter re-runs the kinematics and the
    # classifiers, so ``logical_state`` and the next observation reflect the change.
    def set_object_pose(self, name: str, pos: tuple[float, float, float], yaw: float = 0.0) -> None:
        """Teleport a movable object (centre position, yaw) and zero its velocity."""
        obj = self.scene.objects.get(name)
        if obj is None:
            raise SimError(f"unknown object {name!r}; the scene has {sorted(self.scene.objects)}")
        self.data.qpos[obj.qpos_adr:obj.qpos_adr + 3] = pos
        self.data.qpos[obj.qpos_adr + 3:obj.qpos_adr + 7] = quat_yaw(yaw)
        self.data.qvel[obj.dof_adr:obj.dof_adr + 6] = 0.0
        self.refresh()

    def set_drawer(self, name: str, opening: float) -> None:
        """Set a drawer's opening (m, clipped to its joint range)."""
        region = self.scene.regions.get(name)
        if region is None or region.kind != "drawer":
            drawers = sorted(n for n, r in self.scene.regions.items() if r.kind == "drawer")
            raise SimError(f"unknown drawer {name!r}; the scene has {drawers}")
        self.data.qpos[region.joint_qpos] = np.clip(opening, *region.joint_range)
        self.refresh()

    def set_gripper(self, x: float, y: float, z: float, yaw: float = 0.0,
                    opening: float = MAX_FINGER_OPENING) -> None:
        """Teleport the gripper (TCP pose, finger opening) and make it the commanded pose."""
        g, act = self.scene.gripper_qpos, self.scene.actuators
        for i, v in enumerate((x, y, z, yaw)):
            self.data.qpos[g[i]] = v
            self.data.ctrl[act[i]] = v
        half = float(np.clip(opening / 2, 0.0, MAX_FINGER_OPENING / 2))
        self.data.qpos[g[4]] = self.data.qpos[g[5]] = half
        self.data.ctrl[act[4]] = half
        self.data.qvel[list(self.scene.gripper_dof)] = 0.0
        self.target = np.array([x, y, z, yaw, 2 * half])
        self.refresh()

    def refresh(self) -> None:
        """Recompute kinematics, contacts and the logical state after editing ``data``."""
        mujoco.mj_forward(self.model, self.data)
        self._state = logical_state(self.scene, self.data)
        if not self._states or self._states[-1] != self._state:
            self._states.append(self._state)

    # The full mutable state of the simulator and of this env (MuJoCo's integration state: time, qpos,
    # qvel, act, ctrl, warm start, mocap, ...; the commanded pose, the step counter and the history of
    # logical states behind the Q-Score), so that ``restore`` then ``step`` continues exactly as the
    # original would have: same observations, same info. Used to branch rollouts from one state.
    def snapshot(self) -> dict[str, Any]:
        """A copy of everything a continuation depends on; pass it to :meth:`restore` (on this env or on
        another env of the same task). The dict is opaque: its keys may change between versions."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, physics, spec)
        return {
            "physics": physics,
            "target": self.target.copy(),
            "t": self.t,
            "layout": self.layout,
            "states": list(self._states),
            "state": self._state,
            "rng": self.np_random.bit_generator.state,
        }

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Put the simulator and this env back into the state :meth:`snapshot` returned."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.asarray(snapshot["physics"], dtype=np.float64)
        if physics.shape != (mujoco.mj_stateSize(self.model, spec),):
            raise SimError(f"snapshot does not fit this scene ({physics.shape[0]} state values, "
                           f"the scene has {mujoco.mj_stateSize(self.model, spec)}): taken on another task?")
        mujoco.mj_setState(self.model, self.data, physics, spec)
        self.target = np.array(snapshot["target"], dtype=float)
        self.t = int(snapshot["t"])
        self.layout = snapshot["layout"]
        self._states = list(snapshot["states"])
        self._state = snapshot["state"]
        self._q_cache = None
        self.np_random.bit_generator.state = snapshot["rng"]
        mujoco.mj_forward(self.model, self.data)  # derived quantities (positions, contacts) for rendering

    def render_camera(self, camera: str) -> np.ndarray:
        if self._renderer is None:
            self._renderer = CameraRenderer(self.model, *self.image_size)
        return self._renderer.render(self.data, camera)

    def observation(self) -> dict[str, np.ndarray]:
        """The current observation (as returned by reset/step)."""
        return self._observation()

    def info(self) -> dict[str, Any]:
        """The current info dict (as returned by reset/step)."""
        return self._info()

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {image_key(c): self.render_camera(c) for c in self.cameras}
        obs[STATE_KEY] = self.measured_pose().astype(np.float32)
        return obs

    def _info(self) -> dict[str, Any]:
        # The Q-Score only changes when a new distinct state is appended: cache it on that.
        if self._q_cache is None or self._q_cache[0] != len(self._states):
            q = q_score(self._states, self.reference_plan) if self.reference_plan else None
            self._q_cache = (len(self._states), q)
        q = self._q_cache[1]
        return {
            "logic.state": self._state,
            "logic.state_text": format_state(self._state),
            "success": bool(self.task.goal <= self._state),
            "q_score": q.score if q else 0.0,
            "subgoals_done": q.counted if q else (),
            "task": self.task.name,
            "step": self.t,
        }


def camera_projector(task: str, camera: str) -> Callable[[np.ndarray, np.ndarray], np.ndarray] | None:
    """``f(points [T, 3], q [T, 5]) -> [T, 2]``: world points in ``camera``'s image at each frame (see
    :func:`hwm.sim.render.project_points`), for ``task``'s scene. A static camera ignores q; the wrist
    camera is placed by each frame's recorded TCP pose q = (x, y, z, yaw, opening). None when the task
    is not built in. Used to supervise grounding in image space."""
    from hwm.sim.render import project_points
    from hwm.tasks import list_tasks

    if task not in list_tasks():
        return None
    env = TabletopEnv(task, cameras=())
    env.reset(seed=0)
    name = camera.removeprefix("observation.images.")
    model, data = env.model, env.data
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cam < 0:
        return None
    if model.cam_bodyid[cam] == 0:
        return lambda points, q: project_points(model, data, name, points)
    g = env.scene.gripper_qpos

    def moving(points: np.ndarray, q: np.ndarray) -> np.ndarray:
        out = np.empty((len(points), 2))
        for t in range(len(points)):
            data.qpos[list(g[:4])] = q[t, :4]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            out[t] = project_points(model, data, name, points[t])
        return out

    return moving


def camera_geometry(task: str, cameras: Sequence[str]) -> dict:
    """Pinhole models of ``cameras`` in ``task``'s scene, JSON-able, for policies that reason about rays
    (the VLA's ``triangulate_target``): per camera its vertical field of view (degrees), whether it is
    mounted on the gripper, and its position and rotation (row-major 3x3, columns = the camera's x, y, z
    axes): in the world for a static camera; for a gripper camera relative to the TCP at yaw 0 (it turns
    with the gripper's yaw about the world z axis, see ``base.xml``)."""
    env = TabletopEnv(task, cameras=())
    env.reset(seed=0)
    model, data = env.model, env.data
    g = env.scene.gripper_qpos
    data.qpos[list(g[:4])] = 0.0  # TCP at the origin, yaw 0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    out = {}
    for cam_name in cameras:
        name = cam_name.removeprefix("observation.images.")
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cam < 0:
            raise SimError(f"the scene of {task!r} has no camera {name!r}")
        out[cam_name] = {"fovy": float(model.cam_fovy[cam]), "gripper": bool(model.cam_bodyid[cam] != 0),
                         "pos": [float(v) for v in data.cam_xpos[cam]],
                         "rot": [float(v) for v in data.cam_xmat[cam]]}
    env.close()
    return out
