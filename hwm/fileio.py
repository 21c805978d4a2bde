"""Atomic writes: a file that results are read from is either the old one or the whole new one, never a part.

Every writer goes to a temporary file in the target's own folder (so ``os.replace`` is a rename on one file
system, atomic on POSIX and Windows) and replaces the target only once the writer has returned; a writer that
raises, or a process killed mid-write, leaves the old file (or none) and at most a hidden ``.NAME.*.tmp`` file,
which nothing reads.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def _temp_name(path: Path, keep_suffix: bool) -> Path:
    # Hidden and ending in .tmp, so that globs for finished files (*.json, file-*.parquet) never match it;
    # keep_suffix puts the real suffix last for writers that pick the format from it (matplotlib, PyAV).
    token = secrets.token_hex(4)
    tail = f".tmp{path.suffix}" if keep_suffix else ".tmp"
    return path.with_name(f".{path.name}.{token}{tail}")


def _fsync(path: Path) -> None:
    # Data on disk before the rename: after a power cut the new name never points at an empty file.
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path, keep_suffix: bool = True) -> Iterator[Path]:
    """A temporary path next to ``path`` for writers that need a file name (``pq.write_table``,
    ``fig.savefig``, ``save_file``); it replaces ``path`` when the block ends without an exception and is
    removed otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(path, keep_suffix)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"the writer did not create {tmp} (for {path})")
        _fsync(tmp)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see the module doc)."""
    with atomic_path(path, keep_suffix=False) as tmp:
        # os.open with 0o666 lets the umask decide the mode, as a plain open() would (mkstemp gives 0o600).
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(data)


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (see the module doc)."""
    atomic_write_bytes(path, text.encode(encoding))


def atomic_write_json(path: str | Path, obj: Any, indent: int | None = 1, **kwargs: Any) -> None:
    """``json.dumps(obj)`` to ``path`` atomically; the object is serialized before the file is touched."""
    atomic_write_text(path, json.dumps(obj, indent=indent, **kwargs))


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_json", "atomic_write_text", "sha256_file"]
