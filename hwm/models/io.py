"""Saved models are folders: ``config.json`` and ``model.safetensors``; loading checks both and names any
mismatch. No pickles anywhere. Every load also runs the file checks of :mod:`hwm.models.integrity` (the
packaged folder's manifest when the folder is part of one, a weight file that parses, matches its recorded
digest and holds no NaN or inf).

``config.json`` (format version 2) holds the model's ``type``, then one section per config part, each a
typed dataclass (``model``: what rebuilding the network needs; ``training``; ``inference`` where the model
has run-time options), and ``derived``: values computed from the data when training started (a
vocabulary, camera geometry, feature sizes), which are facts about the checkpoint, not options. Version 1
(one flat dataclass) still loads through ``split_legacy``."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import torch
from safetensors.torch import save_file

from hwm.models.integrity import (
    DIGEST_KEY,
    CheckpointError,
    read_header,
    read_safetensors,
    tensors_digest,
    verify_component,
)

T = TypeVar("T")
CONFIG_FILE, WEIGHTS_FILE = "config.json", "model.safetensors"
PARTS_VERSION = 2


def save_config(folder: str | Path, cfg: Any) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    d = {"type": cfg.type, "format_version": cfg.format_version, **dataclasses.asdict(cfg)}
    (folder / CONFIG_FILE).write_text(json.dumps(d, indent=2, sort_keys=True))


def load_config(folder: str | Path, cls: type[T]) -> T:
    path = Path(folder) / CONFIG_FILE
    d = read_config_json(folder)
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
    try:
        return cls(**{k: v for k, v in d.items() if k in fields})
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: bad config: {err}") from None


def save_parts(folder: str | Path, type_name: str, parts: Mapping[str, Any],
               derived: Mapping[str, Any] | None = None) -> None:
    """Write ``config.json`` (format version 2): ``type``, one section per config part, ``derived``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    d: dict[str, Any] = {"type": type_name, "format_version": PARTS_VERSION}
    d.update({name: dataclasses.asdict(part) for name, part in parts.items()})
    d["derived"] = dict(derived or {})
    (folder / CONFIG_FILE).write_text(json.dumps(d, indent=2, sort_keys=True))


def split_legacy(flat: Mapping[str, Any], classes: Mapping[str, type], derived_keys: tuple[str, ...] = (),
                 removed: Mapping[str, Any] | None = None, path: str = CONFIG_FILE) -> dict[str, Any]:
    """A format-1 (flat) config as a format-2 dict: each field goes to the part whose class has it, the
    ``derived_keys`` to ``derived``; a ``removed`` option (name -> its old default) is dropped when it holds
    that default and refused otherwise (the checkpoint needs code this hwm no longer has)."""
    removed = dict(removed or {})
    owner = {f.name: part for part, cls in classes.items() for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    out: dict[str, Any] = {part: {} for part in classes}
    out["derived"] = {}
    unknown = []
    for key, value in flat.items():
        if key in ("type", "format_version"):
            continue
        if key in derived_keys:
            out["derived"][key] = value
        elif key in owner:
            out[owner[key]][key] = value
        elif key in removed:
            if value != removed[key]:
                raise CheckpointError(f"{path}: trained with {key}={value!r}, an option this hwm no longer has "
                                      f"(see docs/what-we-tried.md)")
        else:
            unknown.append(key)
    if unknown:
        raise CheckpointError(f"{path}: unknown config field(s) {sorted(unknown)}")
    out["type"], out["format_version"] = flat.get("type"), PARTS_VERSION
    return out


def read_config_json(folder: str | Path) -> dict[str, Any]:
    """``config.json`` of a saved model as a dict, with a clear error when it is missing or malformed. Every
    loader starts here, so this is where a packaged component's files are checked against the manifest (once
    per process; :func:`hwm.models.integrity.verify_component`)."""
    path = Path(folder) / CONFIG_FILE
    if not path.is_file():
        gone = "" if Path(folder).is_dir() else " (the folder does not exist)"
        raise CheckpointError(f"{folder} is not a saved model: {CONFIG_FILE} is missing{gone}")
    verify_component(folder)
    try:
        d = json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path}: malformed JSON: {err}") from None
    if not isinstance(d, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(d).__name__}")
    return d


def load_parts(folder: str | Path, type_name: str, classes: Mapping[str, type],
               legacy: Any = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The config parts (``{part: dataclass instance}``) and the ``derived`` dict of a saved model.

    ``legacy``: a function turning a format-1 dict into a format-2 one (usually ``split_legacy`` with the
    model's removed options), or None when the model never had format 1."""
    path = Path(folder) / CONFIG_FILE
    d = read_config_json(folder)
    if d.get("type") != type_name:
        raise CheckpointError(f"{path}: a {d.get('type')!r} model, expected {type_name!r}")
    if d.get("format_version") == 1 and legacy is not None:
        d = legacy(d)
    if d.get("format_version") != PARTS_VERSION:
        raise CheckpointError(f"{path}: format version {d.get('format_version')}, this hwm reads {PARTS_VERSION}")
    extra = sorted(set(d) - set(classes) - {"type", "format_version", "derived"})
    if extra:
        raise CheckpointError(f"{path}: unknown config section(s) {extra}")
    parts = {}
    for part, cls in classes.items():
        section = d.get(part, {})
        if not isinstance(section, dict):
            raise CheckpointError(f"{path}: the {part} section is a {type(section).__name__}, not an object")
        names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(section) - names)
        if unknown:
            raise CheckpointError(f"{path}: unknown {part} config field(s) {unknown}")
        try:
            parts[part] = cls(**section)
        except (TypeError, ValueError) as err:
            raise CheckpointError(f"{path}: bad {part} config: {err}") from None
    derived = d.get("derived", {})
    if not isinstance(derived, dict):
        raise CheckpointError(f"{path}: the derived section is a {type(derived).__name__}, not an object")
    return parts, dict(derived)


def save_weights(folder: str | Path, module: torch.nn.Module, metadata: dict[str, str] | None = None) -> None:
    """``model.safetensors`` with the tensors' digest in its metadata (checked at every load)."""
    state = {k: v.detach().contiguous().cpu() for k, v in module.state_dict().items()}
    # safetensors refuses shared storage (tied embeddings): store each tensor once.
    seen: dict[int, str] = {}
    for k in list(state):
        ptr = state[k].data_ptr()
        if ptr in seen and state[k].shape == state[seen[ptr]].shape:
            state.pop(k)
        else:
            seen[ptr] = k
    meta = {**(metadata or {}), DIGEST_KEY: tensors_digest(state)}
    save_file(state, str(Path(folder) / WEIGHTS_FILE), metadata=meta)


def _weights_path(folder: str | Path) -> Path:
    path = Path(folder) / WEIGHTS_FILE
    if not path.is_file():
        gone = "" if Path(folder).is_dir() else " (the folder does not exist)"
        raise CheckpointError(f"{folder}: {WEIGHTS_FILE} is missing{gone}")
    return path


def read_weights(folder: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """The tensors and metadata of a folder's ``model.safetensors``, checked (the packaged folder's manifest when
    the folder is part of one, a header that parses, the recorded digest, no NaN or inf). Also for folders
    without ``config.json`` (training checkpoints, warm-start sources)."""
    path = _weights_path(folder)
    return read_safetensors(path, vouched=verify_component(folder))


def weights_metadata(folder: str | Path) -> dict[str, str]:
    """The metadata of a folder's ``model.safetensors`` (header only; CheckpointError when it does not parse)."""
    path = _weights_path(folder)
    verify_component(folder)
    return read_header(path)


def load_weights(folder: str | Path, module: torch.nn.Module, strict: bool = True) -> None:
    path = Path(folder) / WEIGHTS_FILE
    state, _ = read_weights(folder)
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
