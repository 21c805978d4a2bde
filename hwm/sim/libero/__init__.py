"""Real LIBERO scenes as a simulator backend (optional: ``make setup-libero``; docs/libero.md).

Importing this package registers ``hwm/Libero-v0`` with gymnasium; LIBERO itself is imported only when an env
is built, so the tasks can be listed and planned without the extra, and a missing extra is one
:class:`LiberoMissing` line with the install command::

    import gymnasium as gym
    import hwm.sim.libero  # noqa: F401  (registers the env)
    env = gym.make("hwm/Libero-v0", task="libero-loho/t1", cameras=())

``gym.make("hwm.sim.libero:hwm/Libero-v0", ...)`` imports this package itself.

Names (loaded on first use): ``LiberoEnv`` (``hwm.sim.libero.env``), ``LiberoExpert``, ``run_libero_expert``
(``hwm.sim.libero.expert``), ``LiberoState`` (``hwm.sim.libero.state``), ``LiberoTask``, ``list_libero_tasks``,
``load_libero_task``, ``require_libero``, ``libero_available``, ``LiberoMissing`` (``hwm.sim.libero.suite``).
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium

import hwm.sim  # noqa: F401  (picks the headless GL backend before anything imports mujoco)

ENV_ID = "hwm/Libero-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="hwm.sim.libero.env:LiberoEnv")

_LAZY = {
    "LiberoEnv": "hwm.sim.libero.env", "LiberoExpert": "hwm.sim.libero.expert",
    "run_libero_expert": "hwm.sim.libero.expert", "LiberoState": "hwm.sim.libero.state",
    "LiberoTask": "hwm.sim.libero.suite", "list_libero_tasks": "hwm.sim.libero.suite",
    "load_libero_task": "hwm.sim.libero.suite", "require_libero": "hwm.sim.libero.suite",
    "libero_available": "hwm.sim.libero.suite", "LiberoMissing": "hwm.sim.libero.suite",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'hwm.sim.libero' has no attribute {name!r}")


def make_libero_env(task: str = "libero-loho/t1", **kwargs: Any) -> gymnasium.Env:
    """Shorthand for ``gymnasium.make("hwm/Libero-v0", task=task, **kwargs)``."""
    return gymnasium.make(ENV_ID, task=task, **kwargs)


__all__ = ["ENV_ID", "make_libero_env", *_LAZY]
