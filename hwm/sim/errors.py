"""Errors raised by the simulator for bad input (unknown scene, object, task; bad actions)."""

from __future__ import annotations

from hwm.errors import HwmError


class SimError(HwmError, ValueError):
    """Bad simulator input: an unknown scene/object/region, a malformed or NaN action, etc."""
