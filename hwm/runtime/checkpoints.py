"""Packaged checkpoints, as the runtime reads them: the packaging itself lives in :mod:`hwm.training.package`
(a recipe's ``package`` stage runs in the training layer); this module keeps the runtime's import and the
``python -m hwm.runtime.checkpoints`` command working.

:func:`open_checkpoints` is what a command calls on a folder of components before it builds anything from it;
the per-file checks themselves run in every model's loader (:mod:`hwm.models.integrity`), so a component loaded
on its own (``hwm plan --model``, ``hwm eval``, a warm start) gets them too."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from hwm.errors import HwmError
from hwm.models.integrity import read_manifest, verify_component
from hwm.training.package import HALF_MIN_ELEMENTS, LIMIT_MB, MANIFEST, main, package, refresh, verify

__all__ = ["HALF_MIN_ELEMENTS", "LIMIT_MB", "MANIFEST", "main", "open_checkpoints", "package", "refresh", "verify",
           "verify_component"]


def open_checkpoints(folder: str | Path, components: Iterable[str] | None = None) -> dict[str, Any] | None:
    """A folder of trained components, checked before use: HwmError when it does not exist or its
    ``manifest.json`` is malformed; with ``components``, each must be there and, when the folder is packaged,
    its files must match the manifest's sha256 (once per process: loading it again checks from the cache).

    Returns the manifest, or None for a folder without one (components trained in place): its components still
    get the checks every load runs (a header that parses, the recorded digest, finite weights)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise HwmError(f"the checkpoints folder {folder} does not exist" if not folder.exists()
                       else f"{folder} is not a folder of checkpoints")
    path = folder / MANIFEST
    manifest = read_manifest(path) if path.is_file() else None
    for name in components or ():
        if manifest is not None and name not in manifest["components"]:
            raise HwmError(f"{path} lists no component {name!r} (it lists {sorted(manifest['components'])})")
        if not (folder / name / "config.json").is_file():
            raise HwmError(f"component {name!r} not found at {folder / name} (expected a saved model folder with "
                           "config.json)")
        verify_component(folder / name)
    return manifest


if __name__ == "__main__":
    raise SystemExit(main())
