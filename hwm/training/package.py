"""Packaged checkpoints: copy trained component folders into a folder such as ``checkpoints/tiny`` with a
manifest that records, for each, what made it (the recipe file and stage with its resolved config, or for
older folders the command, data and seed), the config, the commit, and a sha256 per file (checked when
loading, so a truncated or edited file is a loud error).

``hwm train recipe`` packages through :func:`package` (a recipe's ``package`` stage); the JSON form::

    python -m hwm.training.package checkpoints/recipe.json --out checkpoints/tiny
    python -m hwm.training.package --refresh checkpoints/tiny   # after a config-format upgrade
    python -m hwm.training.package --stamp checkpoints/tiny     # record tensor digests in older weight files
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

from hwm.errors import HwmError
from hwm.fileio import atomic_path, atomic_write_text
from hwm.models.integrity import (
    DIGEST_KEY,
    MANIFEST,
    file_sha256,
    read_manifest,
    read_safetensors,
    sort_metadata,
    tensors_digest,
    verify_component,
)

LIMIT_MB = 50.0
# With float16=True, float32 tensors of at least this many elements are stored as float16 (the
# loaders copy them into the float32 parameters); biases, norms and statistics stay float32.
HALF_MIN_ELEMENTS = 1024


def _sha256(path: Path) -> str:
    return file_sha256(path)  # hashed once per process while the file is unchanged


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


HALF_MARK = "hwm_stored_dtype"  # metadata key of a file stored by _store_half


def _store_half(tensors: dict[str, Any], meta: dict[str, str], dst: Path) -> None:
    import torch
    from safetensors.torch import save_file

    for k, t in tensors.items():
        if t.dtype == torch.float32 and t.numel() >= HALF_MIN_ELEMENTS:
            tensors[k] = t.half()
    save_file(tensors, str(dst), metadata={**meta, HALF_MARK: f"float16 (tensors >= {HALF_MIN_ELEMENTS})",
                                           DIGEST_KEY: tensors_digest(tensors)})  # the digest of what is stored
    sort_metadata(dst)


CONFIG_SECTIONS = ("model", "training", "inference")  # the option sections of a format-2 config.json


def _set_config(name: str, path: Path, changes: dict[str, Any]) -> None:
    """A recipe's ``"set"``: settings of the packaged copy that differ from the trained folder's (e.g. how many
    actions of each chunk the policy executes). Only fields the config already has, in whichever section holds
    them; the manifest records them."""
    path.write_text(json.dumps(_with_set(name, json.loads(path.read_text()), changes), indent=2, sort_keys=True))


def _with_set(name: str, cfg: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    cfg = json.loads(json.dumps(cfg))
    sections = [s for s in CONFIG_SECTIONS if isinstance(cfg.get(s), dict)]
    owner = {k: s for s in sections for k in cfg[s]} if sections else {k: None for k in cfg}
    unknown = sorted(set(changes) - set(owner))
    if unknown:
        raise HwmError(f"{name}: 'set' names {unknown}, not fields of its config.json")
    for key, value in changes.items():
        if owner[key] is None:
            cfg[key] = value
        else:
            cfg[owner[key]][key] = value
    return cfg


def repackaging_changes(name: str, path: str | Path, changes: dict[str, Any] | None,
                        mapping: dict[str, str]) -> bool:
    """Whether a package stage's ``set`` (``changes``) and path rewrites (``mapping``, see ``_replace_paths``)
    change the config.json at ``path``."""
    cfg = json.loads(Path(path).read_text())
    new = _with_set(name, cfg, changes) if changes else cfg
    return _walk_paths(new, mapping) != cfg


def _replace_paths(path: Path, mapping: dict[str, str]) -> None:
    """Rewrite every string of a config.json that is, or starts with, a key of ``mapping`` (a folder of a
    recipe's working directory) to its value, so a packaged config names no scratch path."""
    path.write_text(json.dumps(_walk_paths(json.loads(path.read_text()), mapping), indent=2, sort_keys=True))


def _walk_paths(v: Any, mapping: dict[str, str]) -> Any:
    if isinstance(v, dict):
        return {k: _walk_paths(x, mapping) for k, x in v.items()}
    if isinstance(v, list):
        return [_walk_paths(x, mapping) for x in v]
    if isinstance(v, str):
        for old, new in mapping.items():
            if v == old or v.startswith(old.rstrip("/") + "/"):
                return new
    return v


# Keys of a packaging spec that steer the copy and are not recorded in the manifest.
_SPEC_ONLY = ("source", "source_label", "replace_paths")


def package(recipe: dict[str, dict[str, Any]], out: str | Path, limit_mb: float = LIMIT_MB,
            float16: bool = False, only: list[str] | None = None) -> dict[str, Any]:
    """``recipe``: component name -> {"source": model folder, ...what made it: "recipe" and "stage" with
    "stage_config", or "command", "data", "seed"}, and optionally ``"set"``: {config field: value} changed in
    the packaged copy only (see ``_set_config``), ``"source_label"``: what the manifest records as the source
    instead of the folder's path, ``"replace_paths"``: {folder: text} rewritten in the packaged config.json.

    ``float16`` halves the weight files (see ``HALF_MIN_ELEMENTS``); the source folders are untouched.
    ``only`` repackages these components and keeps every other one as it is in ``out`` (its files are
    verified against the existing manifest, not rewritten, so an update changes only what it names).
    """
    out = Path(out)
    entries = {}
    if only:
        unknown = sorted(set(only) - set(recipe))
        if unknown:
            raise HwmError(f"--only names {unknown}, not in the recipe ({sorted(recipe)})")
        kept = verify(out)["components"]
        missing = sorted(set(recipe) - set(only) - set(kept))
        if missing:
            raise HwmError(f"{out} has no packaged {missing} to keep: package them too")
        entries = {name: kept[name] for name in recipe if name not in only}
    for name, spec in recipe.items():
        if name in entries:
            continue
        src = Path(spec["source"])
        if not (src / "config.json").is_file():
            raise HwmError(f"{name}: {src} is not a saved model folder (config.json missing)")
        dst = out / name
        if dst.exists():
            shutil.rmtree(dst)
        files = [p for p in sorted(src.iterdir()) if p.is_file() and p.suffix in (".json", ".safetensors", ".txt")]
        dst.mkdir(parents=True)
        vouched = verify_component(src)  # a source that is itself a packaged component matches its manifest
        for p in files:
            if p.suffix == ".safetensors":
                # The checks of every load (package nothing that would not load); a file already stored as
                # float16 (a packaged component packaged again) is kept byte for byte.
                tensors, meta = read_safetensors(p, vouched)
                if float16 and not meta.get(HALF_MARK, "").startswith("float16"):
                    _store_half(tensors, meta, dst / p.name)
                    continue
            shutil.copy2(p, dst / p.name)
        if spec.get("set"):
            _set_config(name, dst / "config.json", spec["set"])
        if spec.get("replace_paths"):
            _replace_paths(dst / "config.json", spec["replace_paths"])
        entries[name] = {**{k: v for k, v in spec.items() if k not in _SPEC_ONLY},
                         "source": spec.get("source_label", str(src)),
                         "stored_dtype": "float16" if float16 else "float32",
                         "config": json.loads((dst / "config.json").read_text()),
                         "files": {p.name: {"sha256": _sha256(dst / p.name), "bytes": (dst / p.name).stat().st_size}
                                   for p in files}}
    total = _total_mb(entries)
    if total > limit_mb:
        raise HwmError(f"the checkpoints take {total:.1f} MB, over the {limit_mb:.0f} MB limit")
    entries = {name: entries[name] for name in recipe}  # the recipe's order
    manifest = {"format_version": 1, "commit": _commit(), "total_mb": round(total, 2), "components": entries}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return manifest


def _total_mb(entries: dict[str, Any]) -> float:
    return sum(f["bytes"] for e in entries.values() for f in e["files"].values()) / 2**20


def keep_components(out: str | Path, names: list[str]) -> dict[str, Any]:
    """Remove from a packaged folder every component not in ``names`` (its folder and manifest entry); returns
    the manifest entries kept."""
    out = Path(out)
    manifest = json.loads((out / MANIFEST).read_text())
    comps = manifest["components"]
    for name in set(comps) - set(names):
        shutil.rmtree(out / name, ignore_errors=True)
    manifest["components"] = {n: e for n, e in comps.items() if n in names}
    manifest["total_mb"] = round(_total_mb(manifest["components"]), 2)
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return manifest["components"]


def _files(folder: Path) -> tuple[dict[str, Any], list[tuple[str, str, Path, dict[str, Any]]]]:
    """The manifest of a packaged folder and its (component, file name, path, record) rows, each file present."""
    path = folder / MANIFEST
    if not path.is_file():
        raise HwmError(f"{folder}: {MANIFEST} is missing (package checkpoints with `hwm train recipe` or "
                       "python -m hwm.training.package)")
    manifest = read_manifest(path)  # a malformed file is one error naming it
    assert manifest is not None
    rows = []
    for name, entry in manifest["components"].items():
        for fname, info in entry["files"].items():
            p = folder / name / fname
            if not p.is_file():
                raise HwmError(f"{folder}: {name}/{fname} is missing")
            rows.append((name, fname, p, info))
    return manifest, rows


def _matches(p: Path, info: dict[str, Any]) -> bool:
    return p.stat().st_size == info["bytes"] and _sha256(p) == info["sha256"]


def verify(folder: str | Path) -> dict[str, Any]:
    """Check every file of a packaged folder against its manifest; HwmError names the first mismatch."""
    folder = Path(folder)
    manifest, rows = _files(folder)
    for name, fname, p, info in rows:
        if not _matches(p, info):
            raise HwmError(f"{folder}: {name}/{fname} does not match its manifest checksum (corrupt or edited)")
    return manifest


def refresh(folder: str | Path) -> dict[str, Any]:
    """Re-record the checksums and configs of a packaged folder's ``config.json`` files as they are now (after a
    config-format upgrade rewrote them). Every other file must still match its checksum: weights are never
    re-recorded, so a corrupt weight file stays a loud error."""
    folder = Path(folder)
    manifest, rows = _files(folder)
    for name, fname, p, info in rows:
        if fname == "config.json":
            manifest["components"][name]["config"] = json.loads(p.read_text())
            info.update(sha256=_sha256(p), bytes=p.stat().st_size)
        elif not _matches(p, info):
            raise HwmError(f"{folder}: {name}/{fname} does not match its manifest checksum; --refresh only "
                           "re-records config.json files")
    manifest["total_mb"] = round(sum(info["bytes"] for *_, info in rows) / 2**20, 2)
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return manifest


def stamp(folder: str | Path) -> list[str]:
    """Record the tensors' digest in every weight file of a packaged folder that lacks one (files packaged before
    the digest existed), so that a corrupt copy is caught even without its manifest. The tensors are never
    changed: each file is verified against the manifest first, rewritten with the same tensors and one more
    metadata key, and re-read to prove its digest; then the manifest re-records the file. Returns what it
    stamped."""
    from safetensors.torch import save_file

    from hwm.models.integrity import DIGEST_KEY, read_safetensors, tensors_digest

    folder = Path(folder)
    manifest, rows = _files(folder)
    done = []
    for name, fname, p, info in rows:
        if not fname.endswith(".safetensors"):
            continue
        if not _matches(p, info):
            raise HwmError(f"{folder}: {name}/{fname} does not match its manifest checksum; restore it first")
        tensors, meta = read_safetensors(p, vouched=True)
        if DIGEST_KEY in meta:
            continue
        digest = tensors_digest(tensors)
        with atomic_path(p) as tmp:
            save_file(tensors, str(tmp), metadata={**meta, DIGEST_KEY: digest})
            sort_metadata(tmp)
        again, meta2 = read_safetensors(p)
        if meta2.get(DIGEST_KEY) != digest or tensors_digest(again) != digest:
            raise HwmError(f"{p}: the stamped file does not read back the same tensors")
        info.update(sha256=_sha256(p), bytes=p.stat().st_size)
        done.append(f"{name}/{fname}")
    if done:
        manifest["total_mb"] = round(sum(info["bytes"] for *_, info in rows) / 2**20, 2)
        atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=1))
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recipe", type=Path, nargs="?", help="JSON: component -> {source, command, data, seed}")
    ap.add_argument("--refresh", type=Path, default=None, metavar="FOLDER",
                    help="re-record the config.json checksums and configs of a packaged folder (the weights must "
                         "still match)")
    ap.add_argument("--out", type=Path, default=Path("checkpoints/tiny"))
    ap.add_argument("--float16", action="store_true",
                    help=f"store float32 tensors of >= {HALF_MIN_ELEMENTS} elements as float16 (half the size)")
    ap.add_argument("--only", nargs="+", default=None, metavar="NAME",
                    help="repackage these components; keep the others in --out byte for byte")
    ap.add_argument("--stamp", type=Path, default=None, metavar="FOLDER",
                    help="record the tensors' digest in the weight files of a packaged folder that lack one (the "
                         "tensors stay as they are; the manifest re-records the files)")
    args = ap.parse_args(argv)
    if args.stamp:
        stamped = stamp(args.stamp)
        print(f"stamped {len(stamped)} weight files in {args.stamp}" + (f": {', '.join(stamped)}" if stamped else ""))
        return 0
    if args.refresh:
        m = refresh(args.refresh)
        print(f"re-recorded the configs of {len(m['components'])} components in {args.refresh}")
        return 0
    if args.recipe is None:
        ap.error("give a recipe file, or --refresh FOLDER")
    m = package(json.loads(args.recipe.read_text()), args.out, float16=args.float16, only=args.only)
    print(f"packaged {len(m['components'])} components, {m['total_mb']} MB, into {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
