"""Provenance of an output folder: ``run.json``, written when a run starts, checked when one resumes.

A resumable command (``hwm benchmark``, ``hwm data generate``, ``hwm data recover``) writes into its folder the
options that change its results, the hashes of the checkpoints it reads and the code version. Rerun in the same
folder, it resumes only with the same options and the same checkpoint files: any difference is refused with one
line that names it, so episodes made with different settings are never mixed into one table or dataset.
``force_new`` starts afresh instead: the old results move to ``FOLDER/replaced-TIME/`` (nothing is deleted).

The record (``format_version`` 1)::

    {"format_version": 1, "command": "hwm benchmark",
     "options": {"--set subtask_steps": 400},                     compared on resume
     "checkpoints": {"--checkpoints": {"vla-hwm/model.safetensors": "<sha256>", ...}},   compared
     "code": {"hwm": "0.2.0", "commit": "<git commit or null>"},  a difference is a warning
     "recorded": {"--workers": 2, ...},                           not compared (do not change results)
     "runs": [{"started": "...", "code": {...}, "recorded": {...}}, ...]}   one entry per start

The code version only warns: most commits do not change results, and refusing would force hours of episodes
to be redone after every update; the warning names both versions so a reader can judge.
"""

from __future__ import annotations

import functools
import json
import logging
import subprocess
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from hwm import __version__
from hwm.errors import HwmError
from hwm.fileio import atomic_write_json, sha256_file

log = logging.getLogger(__name__)

RUN_FILE = "run.json"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"


@functools.cache
def git_commit() -> str | None:
    """The commit of the hwm source tree, or None outside a git checkout (an installed package)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return (out.stdout.strip() or None) if out.returncode == 0 else None


def code_version() -> dict[str, str | None]:
    return {"hwm": __version__, "commit": git_commit()}


def checkpoint_hashes(folder: str | Path | None) -> dict[str, str]:
    """{file relative to ``folder``: sha256} of a checkpoints folder: the sha256 its ``manifest.json`` lists per
    component file (the loaders check those), else a hash of every file in it; {} when there is no folder."""
    if folder is None:
        return {}
    folder = Path(folder)
    if not folder.exists():
        return {}
    if folder.is_file():
        return {folder.name: sha256_file(folder)}
    manifest = folder / MANIFEST
    if manifest.is_file():
        try:
            comps = json.loads(manifest.read_text())["components"]
            return {f"{name}/{file}": str(entry["sha256"]) for name, c in sorted(comps.items())
                    for file, entry in sorted(c["files"].items())}
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError):
            pass  # not a manifest we can read: hash the files themselves
    return {str(p.relative_to(folder)): sha256_file(p) for p in sorted(folder.rglob("*"))
            if p.is_file() and not p.name.startswith(".") and not p.name.endswith(".tmp")}


def _show(value: Any) -> str:
    return json.dumps(value, sort_keys=True) if not isinstance(value, str) else value


def differences(old: Mapping[str, Any], new: Mapping[str, Any], where: str) -> list[str]:
    """One phrase per differing key: ``KEY: OLD in WHERE, NEW now`` (``not given`` for a missing key)."""
    out = []
    for key in sorted(set(old) | set(new), key=lambda k: (k not in old, k)):
        a, b = old.get(key, _MISSING), new.get(key, _MISSING)
        if a == b:
            continue
        was = "not given" if a is _MISSING else _show(a)
        now = "not given" if b is _MISSING else _show(b)
        out.append(f"{key}: {was} in {where}, {now} now")
    return out


_MISSING = object()


def checkpoint_differences(old: Mapping[str, Mapping[str, str]], new: Mapping[str, Mapping[str, str]],
                           where: str) -> list[str]:
    out = []
    for role in sorted(set(old) | set(new)):
        a, b = old.get(role, {}), new.get(role, {})
        for file in sorted(set(a) | set(b)):
            if a.get(file) != b.get(file):
                was = f"sha256 {a[file][:12]}" if file in a else "absent"
                now = f"sha256 {b[file][:12]}" if file in b else "absent"
                out.append(f"{role} {file}: {was} in {where}, {now} now")
    return out


def read_run(folder: str | Path) -> dict[str, Any] | None:
    """``FOLDER/run.json``, checked for shape; None when there is none."""
    path = Path(folder) / RUN_FILE
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise HwmError(f"{path}: malformed JSON ({err.__class__.__name__}: {err}); --force-new starts afresh "
                       "(the old results move aside)") from None
    if not isinstance(rec, dict) or not all(isinstance(rec.get(k), dict) for k in ("options", "checkpoints")):
        raise HwmError(f"{path}: not a run record (expected an object with 'options' and 'checkpoints'); "
                       "--force-new starts afresh (the old results move aside)")
    return rec


def move_aside(folder: Path, names: Iterable[str]) -> Path | None:
    """Move the entries ``names`` (glob patterns) of ``folder`` into ``folder/replaced-TIME/``; returns that
    folder, or None when there was nothing to move. Only named entries move: ``--out .`` moves no one's files."""
    entries = sorted({p for pattern in names for p in folder.glob(pattern)})
    if not entries:
        return None
    dest = folder / f"replaced-{time.strftime('%Y%m%d-%H%M%S')}"
    n = 1
    while dest.exists():
        n += 1
        dest = folder / f"replaced-{time.strftime('%Y%m%d-%H%M%S')}-{n}"
    dest.mkdir()
    for p in entries:
        p.rename(dest / p.name)
    return dest


def _refusal(folder: Path, diffs: list[str]) -> HwmError:
    more = f" (and {len(diffs) - 1} more: {'; '.join(diffs[1:])})" if len(diffs) > 1 else ""
    return HwmError(f"{folder} holds results made with other settings: {diffs[0]}{more}; give the same options "
                    f"to resume, or add --force-new to start afresh (the old results move to "
                    f"{folder}/replaced-TIME/)")


def start_run(folder: str | Path, command: str, options: Mapping[str, Any],
              checkpoints: Mapping[str, Mapping[str, str]], recorded: Mapping[str, Any], results: Iterable[str],
              force_new: bool = False, legacy: tuple[Path, Mapping[str, Any]] | None = None,
              defaults: Mapping[str, Any] | None = None) -> Path | None:
    """Check ``folder`` against a previous start and write its ``run.json`` (see the module doc).

    ``results``: glob patterns of the folder's result entries, moved aside by ``force_new``. Results without a
    ``run.json`` come from before provenance was recorded: compared with ``legacy`` (the settings file such a
    folder has, and its options) when given, else resumed with a warning. ``defaults``: values of options added
    since a record was written (a missing one reads as its default). Returns where ``force_new`` moved the old
    results, or None. Raises :class:`HwmError` (one line) for a difference.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    results = list(results)
    path = folder / RUN_FILE
    moved = None
    old = None
    if force_new:
        moved = move_aside(folder, [*results, RUN_FILE])
        if moved:
            log.warning("--force-new: moved the old results of %s to %s", folder, moved)
    else:
        old = read_run(folder)
    if old is not None:
        where = str(path)
        diffs = differences({**(defaults or {}), **old["options"]}, options, where)
        diffs += checkpoint_differences(old["checkpoints"], checkpoints, where)
        if diffs:
            raise _refusal(folder, diffs)
        was, now = old.get("code") or {}, code_version()
        if was != now:
            log.warning("%s was started with hwm %s (commit %s), this is hwm %s (commit %s): its results come "
                        "from both", folder, was.get("hwm"), was.get("commit"), now["hwm"], now["commit"])
    elif not force_new and any(True for pattern in results for _ in folder.glob(pattern)):
        if legacy is not None:
            diffs = differences({**(defaults or {}), **legacy[1]}, options, str(legacy[0]))
            if diffs:
                raise _refusal(folder, diffs)
        else:
            log.warning("%s holds results but no %s (made before hwm recorded its settings): resuming without "
                        "checking that they were made with the same options", folder, RUN_FILE)
    started = {"started": time.strftime("%Y-%m-%d %H:%M:%S"), "code": code_version(), "recorded": dict(recorded)}
    record = {"format_version": FORMAT_VERSION, "command": command, "options": dict(options),
              "checkpoints": {k: dict(v) for k, v in checkpoints.items()},
              # the version that made the first results; each start's is in "runs"
              "code": (old or {}).get("code") or code_version(),
              "recorded": dict(recorded), "runs": [*((old or {}).get("runs") or []), started]}
    atomic_write_json(path, record, sort_keys=True)
    return moved


__all__ = ["RUN_FILE", "checkpoint_hashes", "code_version", "differences", "move_aside", "read_run", "start_run"]
