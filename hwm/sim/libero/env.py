"""The gymnasium environment ``hwm/Libero-v0``: a task of ``hwm/sim/libero/tasks`` in LIBERO's own scene.

The interface of :class:`hwm.sim.env.TabletopEnv` on LIBERO's Panda, built with LIBERO's ``ControlEnv`` from the
task's BDDL file. Control at 20 Hz; the action is LIBERO's: 7 floats in [-1, 1] for its OSC_POSE controller::

    [dx, dy, dz, dax, day, daz, grip]

a change of the end-effector position (up to 5 cm per step) and orientation (axis-angle, world frame, up to 0.5
rad per step), and the gripper (-1 opens, +1 closes; the fingers move a quarter of their range per step).
Out-of-range values are clipped; NaN or infinite values raise :class:`~hwm.sim.SimError`.

Observation (a Dict, LeRobot's LIBERO keys): ``observation.images.agentview`` and ``observation.images.wrist``
(LIBERO's ``agentview`` and ``robot0_eye_in_hand`` cameras, uint8 HWC, upright; only those in ``cameras``) and
``observation.state`` = (end-effector x, y, z [m], its orientation as axis-angle [rad], the two finger joints
[m]) as float32.

``info``: as the built-in env (``logic.state``, ``logic.state_text``, ``success``, ``q_score``,
``subgoals_done``, ``task``, ``step``) plus ``libero.success``, LIBERO's own ``check_success``. ``success`` is
read from our logical state (:mod:`hwm.sim.libero.state`), which uses LIBERO's predicates, so the two agree
whenever no object is held.

``reset(seed=s)`` samples a layout with LIBERO's placement samplers (from a seed drawn from ``s``; LIBERO seeds
numpy's global generator, which is put back afterwards); ``options={"init_state": x}`` starts from a flattened
MuJoCo state instead, ``options={"init_state_index": i}`` from LIBERO's own init state ``i`` of the task (its
suites ship 50 per task; LIBERO-10 does, the LoHo problems have none). Either way it steps ``settle_steps`` no-ops (as
LIBERO's evaluations do), more (up to 60 in all) while objects that LIBERO dropped into the table are still
bouncing off it, and checks that the state reads as the task's initial state.

``rendering="faithful"`` renders as LIBERO does; ``"fast"`` turns multisampling and reflections off (about 2.5x
faster per frame in software rendering, nearly the same image). ``cameras=()`` renders nothing: the fast path
for the scripted expert.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from hwm.logic.codec import format_state
from hwm.logic.core import Atom, GroundAction
from hwm.logic.metrics import q_score
from hwm.sim.errors import SimError
from hwm.sim.libero.state import LiberoState
from hwm.sim.libero.suite import LiberoTask, load_libero_task, require_libero

CONTROL_HZ = 20
CAMERAS = {"agentview": "agentview", "wrist": "robot0_eye_in_hand"}  # ours -> LIBERO's
STATE_KEY = "observation.state"
ACTION_DIM = 7
SETTLE_STEPS = 10
MAX_SETTLE_STEPS = 60
RESET_TRIES = 5
STEPS_PER_PLAN_STEP = 300  # default episode limit = this x reference plan length
RENDERINGS = ("faithful", "fast")
NOOP = np.array([0, 0, 0, 0, 0, 0, -1.0])  # hold the pose, fingers open


def image_key(camera: str) -> str:
    return f"observation.images.{camera}"


class LiberoEnv(gym.Env):
    """A LIBERO task (``libero-loho/t1`` ...) in LIBERO's scene (see the module docstring for spaces)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}
    backend: ClassVar[str] = "libero"  # hwm.sim.backends.backend_of

    def __init__(
        self,
        task: str | LiberoTask = "libero-loho/t1",
        image_size: int | tuple[int, int] = 128,
        cameras: tuple[str, ...] | list[str] = tuple(CAMERAS),
        max_steps: int | None = None,
        render_mode: str | None = None,
        terminate_on_success: bool = True,
        reference_plan: list[GroundAction] | None = None,
        rendering: str = "faithful",
        settle_steps: int = SETTLE_STEPS,
    ):
        require_libero()
        self.libero_task = load_libero_task(task) if isinstance(task, str) else task
        self.task = self.libero_task.spec
        h, w = (image_size, image_size) if isinstance(image_size, int) else tuple(image_size)
        self.image_size = (int(h), int(w))
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise SimError(f"unknown camera(s) {unknown}; choose from {tuple(CAMERAS)}")
        self.cameras = tuple(cameras)
        if render_mode not in (None, "rgb_array"):
            raise SimError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if rendering not in RENDERINGS:
            raise SimError(f"rendering must be one of {RENDERINGS}, got {rendering!r}")
        self.render_mode = render_mode
        self.rendering = rendering
        self.terminate_on_success = terminate_on_success
        self.settle_steps = int(settle_steps)
        if reference_plan is None:
            reference_plan = self.task.plan_actions(self.task.problem())
        self.reference_plan = list(reference_plan)
        self.max_steps = max_steps or STEPS_PER_PLAN_STEP * max(1, len(self.reference_plan))

        from libero.libero.envs.env_wrapper import ControlEnv

        offscreen = bool(self.cameras) or render_mode is not None
        # hard_reset=False: a reset re-samples the layout in the same MuJoCo model (milliseconds) instead of
        # rebuilding the scene from XML (seconds); we end episodes ourselves, so robosuite's horizon is off.
        self.libero = ControlEnv(
            bddl_file_name=str(self.libero_task.bddl),
            camera_names=[CAMERAS[c] for c in self.cameras] or ["agentview"],
            camera_heights=self.image_size[0], camera_widths=self.image_size[1],
            use_camera_obs=bool(self.cameras), has_offscreen_renderer=offscreen,
            hard_reset=False, ignore_done=True, horizon=10**9,
        )
        self.domain = self.libero.env  # LIBERO's problem (a robosuite env): sim, objects, predicates
        self.sim = self.domain.sim
        if offscreen and rendering == "fast":
            self._fast_rendering()
        self.state_reader = LiberoState(self.domain, self.libero_task)
        spaces: dict[str, gym.Space] = {
            image_key(c): gym.spaces.Box(0, 255, (*self.image_size, 3), np.uint8) for c in self.cameras
        }
        low = np.array([-3, -3, -3, -2 * math.pi, -2 * math.pi, -2 * math.pi, -0.05, -0.05], dtype=np.float32)
        spaces[STATE_KEY] = gym.spaces.Box(low, -low, (8,), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.t = 0
        self._raw: dict[str, Any] = {}
        self._states: list[frozenset[Atom]] = []
        self._state: frozenset[Atom] = frozenset()
        self._libero_success = False
        self._q_cache: tuple[int, Any] | None = None
        self._init_states: np.ndarray | None = None  # LIBERO's init states of the task, read on first use

    def _fast_rendering(self) -> None:
        """Multisampling and reflections off: MuJoCo's offscreen buffer is made again without samples."""
        import mujoco

        ctx = self.sim._render_context_offscreen
        self.sim.model._model.vis.quality.offsamples = 0
        ctx.gl_ctx.make_current()
        ctx.con.free()
        ctx._set_mujoco_context_and_buffers()
        ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        init_state = options.get("init_state")
        if options.get("init_state_index") is not None:
            if self._init_states is None:  # read LIBERO's file once per env, not per reset
                from hwm.sim.libero.suite import init_states

                self._init_states = init_states(self.libero_task)
            states = self._init_states
            i = int(options["init_state_index"])
            if not 0 <= i < len(states):
                raise SimError(f"{self.task.name}: init_state_index {i} is out of range (LIBERO has {len(states)})")
            init_state = states[i]
        tries = 1 if init_state is not None else RESET_TRIES
        for _ in range(tries):
            self._raw = self._reset_layout(init_state)
            for _ in range(self.settle_steps):
                self._raw, *_ = self.libero.step(NOOP)
            self._state = self.state_reader()
            # LIBERO drops some objects into the table and they bounce off it: wait for them to land.
            for _ in range(MAX_SETTLE_STEPS - self.settle_steps):
                if self._state == self.task.init:
                    break
                self._raw, *_ = self.libero.step(NOOP)
                self._state = self.state_reader()
            if self._state == self.task.init:
                break
        else:
            raise SimError(
                f"{self.task.name}: the reset scene reads as {format_state(self._state)}, not the task's "
                f"initial state {format_state(self.task.init)} (seed {seed})"
            )
        self.t = 0
        self._libero_success = bool(self.libero.check_success())
        self._states = [self._state]
        self._q_cache = None
        return self._observation(), self._info()

    def _reset_layout(self, init_state: np.ndarray | None) -> dict[str, Any]:
        # The Panda gripper integrates its command across steps and a soft reset keeps it: start from zero as a
        # new env does, so that a seed gives the same episode whatever ran before.
        gripper = self.domain.robots[0].gripper
        gripper.current_action = np.zeros_like(gripper.current_action)
        if init_state is not None:
            self.libero.reset()
            return self.libero.set_init_state(np.asarray(init_state, dtype=np.float64))
        saved = np.random.get_state()  # LIBERO's samplers draw from numpy's global generator
        try:
            self.libero.seed(int(self.np_random.integers(2**31 - 1)))
            return self.libero.reset()
        finally:
            np.random.set_state(saved)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,):
            raise SimError(f"action must have shape (7,) = [dx, dy, dz, dax, day, daz, grip], got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = [i for i in range(ACTION_DIM) if not np.isfinite(a[i])]
            raise SimError(f"action has NaN/inf at index {bad}: {a.tolist()}")
        self._raw, _, done, _ = self.libero.step(np.clip(a, -1.0, 1.0))
        self._libero_success = bool(done)  # LIBERO's step returns its check_success as `done`
        self.t += 1
        self._state = self.state_reader()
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
        if getattr(self, "libero", None) is not None:
            self.libero.close()
            self.libero = None

    # ------------------------------------------------------------------ helpers
    def render_camera(self, camera: str) -> np.ndarray:
        """One upright frame of ``camera`` (ours: agentview, wrist) at ``image_size``."""
        h, w = self.image_size
        img = self.sim.render(camera_name=CAMERAS[camera], width=w, height=h)
        return np.ascontiguousarray(img[::-1])

    def measured_pose(self) -> np.ndarray:
        """q = observation.state: end-effector position, orientation (axis-angle), finger joints."""
        from robosuite.utils.transform_utils import quat2axisangle

        r = self._raw
        return np.concatenate([r["robot0_eef_pos"], quat2axisangle(r["robot0_eef_quat"]),
                               r["robot0_gripper_qpos"]])

    def entity_position(self, name: str) -> np.ndarray:
        """World xyz of a named entity: an object's centre, a region's site centre, the table's top centre."""
        d = self.domain
        if name in d.objects_dict:
            return d.sim.data.body_xpos[d.obj_body_id[name]].copy()
        lt = self.libero_task
        region = dict((r, lib) for r, _, lib in lt.regions) | dict(lt.drawers)
        if name in region:
            return np.array(d.object_states_dict[region[name]].get_geom_state()["pos"], dtype=float)
        if name == "table":
            return np.array(d.workspace_offset, dtype=float)
        raise SimError(f"unknown entity {name!r}; the task has objects {self.task.movables} and regions "
                       f"{[*sorted(region), 'table']}")

    @property
    def logical_state(self) -> frozenset[Atom]:
        return self._state

    @property
    def libero_success(self) -> bool:
        """LIBERO's own ``check_success`` after the last reset/step."""
        return self._libero_success

    def refresh(self) -> None:
        """Recompute kinematics and the logical state after editing the simulator's state."""
        self.sim.forward()
        self._state = self.state_reader()
        self._libero_success = bool(self.libero.check_success())
        if not self._states or self._states[-1] != self._state:
            self._states.append(self._state)

    def snapshot(self) -> dict[str, Any]:
        """A copy of everything a continuation depends on (MuJoCo's state, the gripper's command, the step
        counter, the history behind the Q-Score); pass it to :meth:`restore`. Opaque."""
        gripper = self.domain.robots[0].gripper
        return {"physics": self.sim.get_state().flatten(), "grip": np.array(gripper.current_action),
                "t": self.t, "states": list(self._states), "state": self._state, "raw": dict(self._raw),
                "rng": self.np_random.bit_generator.state}

    def restore(self, snapshot: dict[str, Any]) -> None:
        self.sim.set_state_from_flattened(np.asarray(snapshot["physics"], dtype=np.float64))
        self.sim.forward()
        self.domain.robots[0].gripper.current_action = np.array(snapshot["grip"])
        self.t = int(snapshot["t"])
        self._states = list(snapshot["states"])
        self._state = snapshot["state"]
        self._raw = dict(snapshot["raw"])
        self._libero_success = bool(self.libero.check_success())
        self._q_cache = None
        self.np_random.bit_generator.state = snapshot["rng"]

    def observation(self) -> dict[str, np.ndarray]:
        return self._observation()

    def info(self) -> dict[str, Any]:
        return self._info()

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {image_key(c): np.ascontiguousarray(self._raw[f"{CAMERAS[c]}_image"][::-1]) for c in self.cameras}
        obs[STATE_KEY] = self.measured_pose().astype(np.float32)
        return obs

    def _info(self) -> dict[str, Any]:
        if self._q_cache is None or self._q_cache[0] != len(self._states):
            q = q_score(self._states, self.reference_plan) if self.reference_plan else None
            self._q_cache = (len(self._states), q)
        q = self._q_cache[1]
        return {
            "logic.state": self._state,
            "logic.state_text": format_state(self._state),
            "success": bool(self.task.goal <= self._state),
            "libero.success": self._libero_success,
            "q_score": q.score if q else 0.0,
            "subgoals_done": q.counted if q else (),
            "task": self.task.name,
            "step": self.t,
        }
