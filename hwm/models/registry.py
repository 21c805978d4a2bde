"""Where each model's configuration lives, for ``hwm config show`` and the generated config reference.

Each configuration module defines ``PRESET_NAMES`` and ``config_parts(preset) -> {part: dataclass}``
(``model``, ``training`` and, where the model has run-time options, ``inference``). Importing a
configuration module must stay cheap: no torch, no transformers.
"""

from __future__ import annotations

import importlib
from types import ModuleType

CONFIG_MODULES: dict[str, str] = {
    "encoder": "hwm.models.encoder.configuration_encoder",
    "lwm": "hwm.models.lwm.configuration_lwm",
    "state": "hwm.models.state.configuration_state",
    "vwm": "hwm.models.vwm.configuration_vwm",
    "vwm-pixel": "hwm.models.vwm.configuration_pixel",
    "vla": "hwm.models.vla.configuration_vla",
}


def config_module(model: str) -> ModuleType:
    from hwm.errors import HwmError

    if model not in CONFIG_MODULES:
        raise HwmError(f"unknown model {model!r}; choose from {sorted(CONFIG_MODULES)}")
    return importlib.import_module(CONFIG_MODULES[model])
