"""``meta/annotation_report.json``: what ``hwm data annotate`` found, per episode, merged across runs.

A report never shrinks: annotating some episodes (``--episodes 3-5``) replaces those episodes' results and keeps
the others', and an empty selection is refused, so a bad range cannot overwrite a full report with an empty one.
The totals are recomputed from the per-episode results::

    {"format_version": 2, "episodes": 12, "skipped_recovery_episodes": [], "frames": 1880, "agreement": 0.999,
     "disagreements": [{"episode": 3, "frame": 17, "recorded": "...", "derived": "..."}, ...],   (first 200)
     "per_episode": {"3": {"length": 160, "frames": 160, "agree": 158, "disagreements": [...]},  (first 10 each)
                     "7": {"length": 40, "skipped": "recovery"}, ...}}

``length`` is the episode's frame count when it was replayed: :func:`stale_episodes` names the episodes whose
data changed since. An older report, without ``per_episode``, can only be replaced by annotating every episode.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hwm.data.lerobot_format import DatasetError
from hwm.fileio import atomic_write_json

REPORT = "meta/annotation_report.json"
FORMAT_VERSION = 2
LISTED = 200  # disagreements listed in the report's top-level list
LISTED_PER_EPISODE = 10


def _number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _shape_problem(rep: object) -> str | None:
    """What makes ``rep`` no annotation report (None: it is one)."""
    if not isinstance(rep, dict):
        return f"expected a JSON object, found {type(rep).__name__}"
    if not _number(rep.get("frames")) or rep["frames"] < 0:
        return "'frames' must be a non-negative number"
    if rep.get("agreement") is not None and (not _number(rep["agreement"]) or not 0 <= rep["agreement"] <= 1):
        return "'agreement' must be null or a number in [0, 1]"
    if not isinstance(rep.get("disagreements"), list):
        return "'disagreements' must be a list"
    per = rep.get("per_episode")
    if per is not None:
        if not isinstance(per, dict):
            return "'per_episode' must be an object"
        for key, e in per.items():
            if not key.isdigit() or not isinstance(e, dict):
                return f"'per_episode' entry {key!r} must be an episode index with an object"
            if "skipped" not in e and not all(_number(e.get(k)) for k in ("frames", "agree", "length")):
                return f"'per_episode' entry {key!r} needs numbers 'length', 'frames' and 'agree'"
    return None


def read_report(root: str | Path) -> dict[str, Any] | None:
    """The dataset's annotation report, checked for shape; None when there is none. A malformed one is a
    :class:`DatasetError` naming the file (one line)."""
    path = Path(root) / REPORT
    if not path.is_file():
        return None
    try:
        rep = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path}: malformed JSON ({type(err).__name__}: {err}); `hwm data annotate "
                           f"{root}` writes it anew") from None
    problem = _shape_problem(rep)
    if problem:
        raise DatasetError(f"{path}: not an annotation report: {problem}; `hwm data annotate {root}` writes it anew")
    return rep


def merge(old: Mapping[str, Any] | None, new: Mapping[int, Mapping[str, Any]], n_episodes: int) -> dict[str, Any]:
    """The report with the per-episode results ``new`` in place of the old ones for those episodes; entries of
    episodes the dataset no longer has are dropped."""
    per = {int(k): v for k, v in ((old or {}).get("per_episode") or {}).items() if int(k) < n_episodes}
    per.update({int(k): dict(v) for k, v in new.items()})
    compared = {k: v for k, v in per.items() if "skipped" not in v}
    frames = sum(int(v["frames"]) for v in compared.values())
    agree = sum(int(v["agree"]) for v in compared.values())
    listed = [d for k in sorted(compared) for d in compared[k].get("disagreements", [])][:LISTED]
    return {"format_version": FORMAT_VERSION, "episodes": len(compared),
            "skipped_recovery_episodes": sorted(k for k, v in per.items() if v.get("skipped") == "recovery"),
            "frames": frames, "agreement": agree / frames if frames else None, "disagreements": listed,
            "per_episode": {str(k): per[k] for k in sorted(per)}}


def write_report(root: str | Path, report: Mapping[str, Any]) -> Path:
    path = Path(root) / REPORT
    atomic_write_json(path, report)
    return path


def stale_episodes(report: Mapping[str, Any], lengths: list[int]) -> list[int]:
    """Episodes whose frame count differs from the one the report replayed (their data changed since)."""
    per = report.get("per_episode") or {}
    return sorted(int(k) for k, v in per.items() if int(k) < len(lengths) and "length" in v
                  and int(v["length"]) != lengths[int(k)])


__all__ = ["REPORT", "merge", "read_report", "stale_episodes", "write_report"]
