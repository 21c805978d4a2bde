"""Simulator backends: the built-in tabletop simulator and LIBERO's scenes, behind one small interface.

The command line (``hwm sim``, ``hwm tasks``) and the dataset pipeline (``hwm data generate`` / ``annotate``)
pick a backend by name and ask it for task names, an env and an expert rollout, so the same recording, video,
annotation and dataset code runs on either. Nothing here imports LIBERO: :meth:`Backend.require` says in one
line how to install it, and a LIBERO task can be listed and planned without it.

- ``builtin``: :class:`hwm.sim.env.TabletopEnv` (5-D actions), :func:`hwm.sim.expert.run_expert`.
- ``libero``: :class:`hwm.sim.libero.env.LiberoEnv` (LIBERO's 7-D OSC_POSE actions),
  :func:`hwm.sim.libero.expert.run_libero_expert`. Its datasets use the feature names of the community's LIBERO
  datasets in LeRobot format (``observation.images.image``, ``observation.images.wrist_image``, an 8-D
  ``observation.state``, a 7-D ``action``: docs/libero.md).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from hwm.errors import TaskError
from hwm.logic.core import GroundAction
from hwm.sim.errors import SimError
from hwm.tasks import TaskSpec

BUILTIN, LIBERO = "builtin", "libero"
BACKENDS = (BUILTIN, LIBERO)
CAMERAS = ("agentview", "wrist")  # both envs' camera names; observation key: observation.images.<camera>


@dataclass(frozen=True)
class Backend:
    """What the command line and the dataset pipeline need of a simulator (see the module docstring)."""

    name: str
    default_image_size: int
    robot_type: str  # meta/info.json's robot_type of its datasets
    # Env camera -> dataset feature key, and per vector feature the names of its dimensions.
    camera_keys: Mapping[str, str] = field(default_factory=lambda: {c: f"observation.images.{c}" for c in CAMERAS})
    feature_names: Mapping[str, Sequence[str]] = field(default_factory=dict)

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.camera_keys)

    def require(self) -> None:
        """Raise a one-line :class:`hwm.errors.HwmError` with the install command if the backend is missing."""

    def available(self) -> bool:
        return True

    def list_tasks(self, suite: str | None = None) -> list[str]:
        raise NotImplementedError

    def load_task(self, name: str) -> TaskSpec:
        """The task (name or, for the built-in backend, a task file); errors name the task or the file."""
        raise NotImplementedError

    def suites(self) -> tuple[str, ...]:
        """The suite names ``task_names`` expands."""
        raise NotImplementedError

    def task_names(self, text: str) -> list[str]:
        """Comma-separated suite names and task names, in order; each task is loaded here, so a typo fails early."""
        suites = self.suites()
        names: list[str] = []
        for part in (t.strip() for t in text.split(",")):
            if part in suites:
                names += self.list_tasks(part)
            elif part:
                self.load_task(part)
                names.append(part)
        return names

    def check_expert_options(self, missed_grasp: float = 0.0, aim_error: float = 0.0, place_spot: str = "best") -> None:
        """Refuse, in one line, expert options the backend's expert does not have (the built-in one has them all)."""

    def make_env(self, task: str | TaskSpec, *, image_size: int | None = None, cameras: Sequence[str] = CAMERAS,
                 terminate_on_success: bool = True, max_steps: int | None = None) -> gym.Env:
        raise NotImplementedError

    def run_expert(self, env: gym.Env, plan: Sequence[GroundAction] | None = None, *, seed: int | None = None,
                   on_step: Callable[[Any], None] | None = None, on_subtask: Callable[[Any], None] | None = None,
                   imperfections: Any = None, max_attempts: int = 3) -> Any:
        """Run the backend's scripted expert (a :class:`hwm.sim.expert.RolloutResult`)."""
        raise NotImplementedError

    def expert(self, env: gym.Env) -> Any:
        """The backend's scripted expert on ``env`` (``execute(action, attempt)`` yields actions; ``_hold()``)."""
        raise NotImplementedError

    def episode_meta(self, result: Any) -> dict[str, Any]:
        """What a dataset episode records about the backend besides the built-in fields (seed, plan, outcome)."""
        return {}

    def dataset_image(self, image: np.ndarray) -> np.ndarray:
        """A camera frame as the backend's datasets store it (the env's frame, by default)."""
        return image


class BuiltinBackend(Backend):
    def list_tasks(self, suite: str | None = None) -> list[str]:
        from hwm.tasks import list_tasks

        return list_tasks(suite)

    def suites(self) -> tuple[str, ...]:
        from hwm.tasks import list_suites

        return tuple(list_suites())

    def load_task(self, name: str) -> TaskSpec:
        from hwm.sim.libero.suite import list_libero_tasks
        from hwm.tasks import load_task

        if name in list_libero_tasks():  # a LIBERO name: say where it is rather than "unknown task"
            raise TaskError(f"{name!r} is a task of the LIBERO backend: add `--backend libero`")
        return load_task(name)

    def make_env(self, task: str | TaskSpec, *, image_size: int | None = None, cameras: Sequence[str] = CAMERAS,
                 terminate_on_success: bool = True, max_steps: int | None = None) -> gym.Env:
        from hwm.sim.env import TabletopEnv

        return TabletopEnv(task, image_size=image_size or self.default_image_size, cameras=tuple(cameras),
                           terminate_on_success=terminate_on_success, max_steps=max_steps)

    def run_expert(self, env: gym.Env, plan: Sequence[GroundAction] | None = None, *, seed: int | None = None,
                   on_step: Callable[[Any], None] | None = None, on_subtask: Callable[[Any], None] | None = None,
                   imperfections: Any = None, max_attempts: int = 3) -> Any:
        from hwm.sim.expert import run_expert

        return run_expert(env, plan, seed=seed, on_step=on_step, on_subtask=on_subtask,
                          imperfections=imperfections, max_attempts=max_attempts)

    def expert(self, env: gym.Env) -> Any:
        from hwm.sim.expert import Expert

        return Expert(env.unwrapped)


class LiberoBackend(Backend):
    def require(self) -> None:
        from hwm.sim.libero.suite import require_libero

        require_libero()

    def available(self) -> bool:
        from hwm.sim.libero.suite import libero_available

        return libero_available()

    def suites(self) -> tuple[str, ...]:
        return ("libero-loho", "libero-10")

    def list_tasks(self, suite: str | None = None) -> list[str]:
        from hwm.sim.libero.suite import list_libero_tasks

        return list_libero_tasks(suite)

    def check_expert_options(self, missed_grasp: float = 0.0, aim_error: float = 0.0, place_spot: str = "best") -> None:
        if missed_grasp or aim_error or place_spot != "best":
            raise SimError("the LIBERO expert makes no deliberate mistakes or random placements (missed grasps, aim "
                           "errors, place spots other than 'best'): those are options of --backend builtin")

    def load_task(self, name: str) -> TaskSpec:
        from hwm.sim.libero.suite import load_libero_task

        return load_libero_task(name).spec

    def make_env(self, task: str | TaskSpec, *, image_size: int | None = None, cameras: Sequence[str] = CAMERAS,
                 terminate_on_success: bool = True, max_steps: int | None = None) -> gym.Env:
        from hwm.sim.libero.env import LiberoEnv

        # LIBERO builds its scene from the task's BDDL file, found by name (a TaskSpec carries no BDDL).
        return LiberoEnv(task if isinstance(task, str) else task.name, image_size=image_size or self.default_image_size,
                         cameras=tuple(cameras), terminate_on_success=terminate_on_success, max_steps=max_steps)

    def run_expert(self, env: gym.Env, plan: Sequence[GroundAction] | None = None, *, seed: int | None = None,
                   on_step: Callable[[Any], None] | None = None, on_subtask: Callable[[Any], None] | None = None,
                   imperfections: Any = None, max_attempts: int = 3) -> Any:
        from hwm.sim.libero.expert import run_libero_expert

        if imperfections is not None:
            self.check_expert_options(imperfections.missed_grasp, imperfections.aim_error, imperfections.place_spot)
        return run_libero_expert(env, plan, seed=seed, on_step=on_step, on_subtask=on_subtask,
                                 max_attempts=max_attempts)

    def expert(self, env: gym.Env) -> Any:
        from hwm.sim.libero.expert import LiberoExpert

        return LiberoExpert(env.unwrapped)

    def episode_meta(self, result: Any) -> dict[str, Any]:
        # The seed alone replays the episode: LIBERO's samplers draw the layout from it (hwm/Libero-v0's reset).
        return {"backend": self.name, "libero_success": bool(result.libero_success)}

    def dataset_image(self, image: np.ndarray) -> np.ndarray:
        # The community's LIBERO datasets hold LIBERO's render turned by 180 degrees (raw[::-1, ::-1], what OpenVLA,
        # openpi and LeRobot feed their LIBERO policies); the env's frame is raw[::-1]: mirror it to match them.
        return np.ascontiguousarray(image[:, ::-1])


_BACKENDS: dict[str, Backend] = {
    BUILTIN: BuiltinBackend(BUILTIN, default_image_size=128, robot_type="hwm_floating_gripper"),
    # Names as in the community's LIBERO datasets (HuggingFaceVLA/libero, lerobot/libero_*_image).
    LIBERO: LiberoBackend(
        LIBERO, default_image_size=256, robot_type="libero_panda",
        camera_keys={"agentview": "observation.images.image", "wrist": "observation.images.wrist_image"},
        feature_names={
            "observation.state": ("x", "y", "z", "axis_angle1", "axis_angle2", "axis_angle3", "gripper", "gripper"),
            "action": ("x", "y", "z", "axis_angle1", "axis_angle2", "axis_angle3", "gripper"),
        },
    ),
}


def task_backend(name: str) -> Backend:
    """The backend a task or suite name belongs to: LIBERO's start with its suites' names (``libero-loho/t1``)."""
    libero = _BACKENDS[LIBERO]
    return libero if name.split("/")[0] in libero.suites() else _BACKENDS[BUILTIN]


def task_names(text: str) -> list[str]:
    """Comma-separated suites and task names of either backend, in order, each loaded (a typo fails here)."""
    return [n for part in text.split(",") if part.strip() for n in task_backend(part.strip()).task_names(part)]


def backend_of(env: gym.Env) -> Backend:
    """The backend an env belongs to (each env class names its own: ``backend = "libero"``)."""
    return get_backend(getattr(env.unwrapped, "backend", BUILTIN))


def get_backend(name: str) -> Backend:
    """The backend called ``name`` (``builtin`` or ``libero``)."""
    if name not in _BACKENDS:
        raise SimError(f"unknown simulator backend {name!r}; choose from {', '.join(BACKENDS)}")
    return _BACKENDS[name]


__all__ = ["BACKENDS", "BUILTIN", "LIBERO", "Backend", "backend_of", "get_backend"]
