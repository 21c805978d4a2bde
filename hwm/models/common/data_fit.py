"""A model's config against a dataset, checked before training: each mismatch is one line with the fix.

LIBERO's datasets (``hwm data generate --backend libero`` and the community's) have an 8-D state, a 7-D action
and LIBERO's object names, where the presets assume the built-in simulator's 5-D state and action and its names.
"""

from __future__ import annotations

from typing import Any

from hwm.errors import HwmError

LIBERO_HINT = "(LIBERO's datasets: state_dim=8 action_dim=7 symbols=libero)"


def check_fit(reader: Any, *, state_dim: int | None = None, action_dim: int | None = None,
              symbols: str | None = None) -> None:
    """``reader``: a :class:`hwm.data.lerobot_format.DatasetReader`; ``None`` skips a check."""
    features = reader.info["features"]
    for key, name, want in (("observation.state", "state_dim", state_dim), ("action", "action_dim", action_dim)):
        if want is None or key not in features:
            continue
        have = int(features[key]["shape"][0])
        if have != want:
            raise HwmError(f"{reader.root}: {key} is {have}-D, the model's {name} is {want}: train with "
                           f"--set {name}={have} {LIBERO_HINT}")
    if symbols is not None and symbols != "libero":
        from hwm.sim.backends import task_backend

        tasks = sorted({e["hwm"].get("task_name") or e["hwm"].get("task") or "" for e in reader.episodes} - {""})
        libero = [t for t in tasks if task_backend(t).name == "libero"]
        if libero:
            raise HwmError(f"{reader.root}: LIBERO tasks ({', '.join(libero[:3])}) name objects outside the "
                           f"{symbols} symbol vocabulary: train with --set symbols=libero")
