"""What loading a saved model checks about its files, every time it loads (:mod:`hwm.models.io` calls these):

- when the folder is a component of a packaged checkpoints folder (its parent holds a ``manifest.json`` that
  lists it), every file the manifest records for it matches its sha256;
- the weight file's header parses (a truncated or corrupted file is one error naming it, not a safetensors
  traceback);
- the tensors are the bytes that were saved: ``save_weights`` records their sha256 in the file's metadata
  (``hwm_weights_sha256``; files saved before it have none and skip this check);
- no float tensor holds NaN or inf.

A malformed ``manifest.json`` is one error naming it. Each check runs once per file per process (keyed by path,
size and modification time; a file changed in the last 2 s is checked every time), so a worker that loads the
same components again hashes nothing twice. Reading a manifest imports neither torch nor numpy.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hwm.errors import HwmError

if TYPE_CHECKING:
    import torch

MANIFEST = "manifest.json"
DIGEST_KEY = "hwm_weights_sha256"


class CheckpointError(HwmError):
    """A saved model is missing, of another type or version, corrupt, or does not fit its config."""


_Key = tuple[str, int, int]
_FILE_SHA: dict[_Key, str] = {}  # (resolved path, size, mtime) -> sha256 of the file
_CONTENT_OK: set[_Key] = set()  # weight files whose tensors matched their recorded digest
_FINITE_OK: set[_Key] = set()
_WARNED: set[str] = set()
log = logging.getLogger(__name__)


# File times advance in ticks of a few milliseconds, so a file rewritten just after it was hashed can keep its
# size and time: results for a file changed less than this long ago are not kept (git's "racy clean" rule).
SETTLED_NS = 2_000_000_000


def _key(path: Path) -> _Key:
    st = path.stat()
    return str(path.resolve()), st.st_size, st.st_mtime_ns


def _settled(key: _Key) -> bool:
    return time.time_ns() - key[2] > SETTLED_NS


def _hash_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file, hashed once per process while its size and modification time stay the same."""
    path = Path(path)
    key = _key(path)
    if key not in _FILE_SHA:
        digest = _hash_file(path)
        if not _settled(key):
            return digest
        _FILE_SHA[key] = digest
    return _FILE_SHA[key]


def _check_manifest(path: Path, d: Any, require: bool) -> dict[str, Any] | None:
    if not isinstance(d, dict) or not isinstance(d.get("components"), dict):
        if not require:
            return None  # another tool's manifest.json (e.g. a trace folder's), not a checkpoints manifest
        raise CheckpointError(f"{path}: not a checkpoints manifest (no \"components\" object)")
    for name, entry in d["components"].items():
        files = entry.get("files") if isinstance(entry, dict) else None
        if not isinstance(files, dict) or not all(
                isinstance(i, dict) and isinstance(i.get("sha256"), str) and isinstance(i.get("bytes"), int)
                for i in files.values()):
            raise CheckpointError(f"{path}: component {name!r} has no valid \"files\" record "
                                  "({file: {\"sha256\": ..., \"bytes\": ...}})")
    return d


def read_manifest(path: str | Path, require: bool = True) -> dict[str, Any] | None:
    """The parsed ``manifest.json`` of a packaged checkpoints folder; CheckpointError (one line naming the file)
    when it is not JSON or not such a manifest. ``require=False``: valid JSON that is not a checkpoints
    manifest gives None. Parsed anew each time (a fraction of a millisecond), so callers may edit the dict."""
    path = Path(path)
    try:
        d = json.loads(path.read_bytes())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: malformed JSON (line {err.lineno}, column {err.colno}: {err.msg}); "
                              "restore the file or package the folder again") from None
    except UnicodeDecodeError:
        raise CheckpointError(f"{path}: not text (corrupt); restore the file or package the folder again") from None
    return _check_manifest(path, d, require)


def manifest_entry(folder: str | Path) -> tuple[Path, dict[str, Any]] | None:
    """(the manifest, this component's record) when ``folder`` is a component listed by the ``manifest.json``
    of its parent folder; None otherwise."""
    real = Path(folder).resolve()  # a link to a packaged component is checked against its own manifest
    path = real.parent / MANIFEST
    if not path.is_file():
        return None
    manifest = read_manifest(path, require=False)
    if manifest is None or real.name not in manifest["components"]:
        return None
    return path, manifest["components"][real.name]


def verify_component(folder: str | Path) -> bool:
    """Check a model folder's files against the manifest of the packaged folder it belongs to: True when a
    manifest lists it (and every file it records matches), False when none does. CheckpointError names the
    first file that is missing or differs."""
    folder = Path(folder)
    found = manifest_entry(folder)
    if found is None:
        return False
    path, entry = found
    for fname, info in entry["files"].items():
        p = folder / fname
        if not p.is_file():
            raise CheckpointError(f"{p} is missing (listed in {path})")
        if p.stat().st_size != info["bytes"] or file_sha256(p) != info["sha256"]:
            raise CheckpointError(f"{p} does not match its sha256 in {path} (corrupt or edited)")
    return True


def tensors_digest(tensors: Mapping[str, torch.Tensor]) -> str:
    """sha256 over the tensors' names, dtypes, shapes and bytes, in name order (independent of the file layout,
    so the same digest can be computed before writing and after reading)."""
    import torch

    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().contiguous().cpu()
        h.update(f"{name}\0{t.dtype}\0{tuple(t.shape)}\0".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy())
    return h.hexdigest()


def _all_finite(t: torch.Tensor) -> bool:
    import numpy as np
    import torch

    if t.dtype == torch.bfloat16:  # numpy has no bfloat16
        return bool(torch.isfinite(t).all())
    return bool(np.isfinite(t.numpy()).all())  # several times faster than torch.isfinite on CPU (float16 most)


def check_finite(tensors: Mapping[str, torch.Tensor], path: str | Path) -> None:
    """CheckpointError naming the first float tensor that holds NaN or inf."""
    import torch

    for name in sorted(tensors):
        t = tensors[name]
        if t.is_floating_point() and not _all_finite(t):
            bad = int((~torch.isfinite(t)).sum())
            raise CheckpointError(f"{path}: tensor {name} holds {bad} non-finite value(s) (NaN or inf): the file is "
                                  "corrupt or the training diverged")


def sort_metadata(path: str | Path) -> None:
    """Rewrite a safetensors file's metadata in sorted key order, in place (same length, same tensors).
    safetensors writes it in hash order, which differs from one process to the next: sorted, packaging the same
    tensors again gives the same bytes, and git stores a rebuilt but unchanged component once."""
    import struct

    with open(path, "r+b") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        header = json.loads(f.read(n))
        meta = header.pop("__metadata__", None)
        if not meta:
            return
        text = json.dumps({"__metadata__": dict(sorted(meta.items())), **header}, separators=(",", ":"),
                          ensure_ascii=False).encode()
        if len(text) > n:  # not the compact form safetensors writes: leave the file as it is
            return
        f.seek(8)
        f.write(text + b" " * (n - len(text)))


def read_header(path: str | Path) -> dict[str, str]:
    """The metadata of a safetensors file; CheckpointError naming it when its header does not parse."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), "pt") as f:
            return dict(f.metadata() or {})
    except SafetensorError as err:
        raise CheckpointError(f"{path}: not a readable safetensors file, truncated or corrupt ({err})") from None


def read_safetensors(path: str | Path, vouched: bool = False) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """The tensors and metadata of a weight file, checked: the header parses, the tensors match the digest the
    file records (when it records one; ``vouched``: a manifest's sha256 already matched the whole file), none is
    NaN or inf."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    try:
        with safe_open(str(path), "pt") as f:
            meta = dict(f.metadata() or {})
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open is not a dict)
    except SafetensorError as err:
        raise CheckpointError(f"{path}: not a readable safetensors file, truncated or corrupt ({err})") from None
    key = _key(path)
    want = meta.get(DIGEST_KEY)
    if not vouched and want is None and "hwm_stored_dtype" in meta and key[0] not in _WARNED:
        # Packaged weights of before the digest: only the manifest could vouch for them, and none does.
        _WARNED.add(key[0])
        log.warning("%s: packaged weights that no manifest.json lists and that record no digest: their bytes cannot "
                    "be checked (restore the packaged folder's manifest.json)", path)
    if not vouched and want is not None and key not in _CONTENT_OK:
        if tensors_digest(tensors) != want:
            raise CheckpointError(f"{path}: the tensors do not match the sha256 recorded in the file's header "
                                  "(corrupt or edited)")
        if _settled(key):
            _CONTENT_OK.add(key)
    if key not in _FINITE_OK:
        check_finite(tensors, path)
        if _settled(key):
            _FINITE_OK.add(key)
    return tensors, meta
