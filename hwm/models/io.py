"""Saved models are folders: ``config.json`` (a typed dataclass with ``type`` and ``format_version``)
and ``model.safetensors``; loading checks both and names any mismatch. No pickles anywhere."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, TypeVar

import torch
from safetensors.torch import load_file, save_file

from hwm.errors import HwmError

T = TypeVar("T")
CONFIG_FILE, WEIGHTS_FILE = "config.json", "model.safetensors"


class CheckpointError(HwmError):
    """A saved model is missing, of another type or version, or does not fit its config."""


def save_config(folder: str | Path, cfg: Any) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    d = {"type": cfg.type, "format_version": cfg.format_version, **dataclasses.asdict(cfg)}
    (folder / CONFIG_FILE).write_text(json.dumps(d, indent=2, sort_keys=True))


def load_config(folder: str | Path, cls: type[T]) -> T:
    path = Path(folder) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(f"{folder} is not a saved model: {CONFIG_FILE} is missing")
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: malformed JSON: {err}") from None
    want_type, want_version = cls.type, cls.format_version  # type: ignore[attr-defined]
    if d.get("type") != want_type:
        raise CheckpointError(f"{path}: a {d.get('type')!r} model, expected {want_type!r}")
    if d.get("format_version") != want_version:
        raise CheckpointError(
            f"{path}: format version {d.get('format_version')}, this hwm reads {want_version}"
        )
    fields = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(d) - fields - {"type", "format_version"})
    if unknown:
        raise CheckpointError(f"{path}: unknown config field(s) {unknown}")
    return cls(**{k: v for k, v in d.items() if k in fields})


def save_weights(folder: str | Path, module: torch.nn.Module, metadata: dict[str, str] | None = None) -> None:
    state = {k: v.detach().contiguous().cpu() for k, v in module.state_dict().items()}
    # safetensors refuses shared storage (tied embeddings): store each tensor once.
    seen: dict[int, str] = {}
    for k in list(state):
        ptr = state[k].data_ptr()
        if ptr in seen and state[k].shape == state[seen[ptr]].shape:
            state.pop(k)
        else:
            seen[ptr] = k
    save_file(state, str(Path(folder) / WEIGHTS_FILE), metadata=metadata)


def load_weights(folder: str | Path, module: torch.nn.Module, strict: bool = True) -> None:
    path = Path(folder) / WEIGHTS_FILE
    if not path.is_file():
        raise CheckpointError(f"{folder}: {WEIGHTS_FILE} is missing")
    state = load_file(str(path))
    own = module.state_dict()
    missing = [k for k in own if k not in state]
    # Tied weights are stored once; accept a missing key whose tensor is shared with a stored one.
    stored = {own[s].data_ptr() for s in state if s in own}
    missing = [k for k in missing if own[k].data_ptr() not in stored]
    unexpected = [k for k in state if k not in own]
    wrong = [k for k in state if k in own and state[k].shape != own[k].shape]
    if strict and (missing or unexpected or wrong):
        parts = []
        if wrong:
            parts.append("shape mismatch: " + ", ".join(
                f"{k} {tuple(state[k].shape)} vs {tuple(own[k].shape)}" for k in wrong[:5]))
        if missing:
            parts.append(f"missing: {missing[:5]}")
        if unexpected:
            parts.append(f"unexpected: {unexpected[:5]}")
        raise CheckpointError(f"{path} does not fit the model of {folder}/{CONFIG_FILE}: " + "; ".join(parts))
    module.load_state_dict(state, strict=False)
