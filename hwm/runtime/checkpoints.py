"""Packaged checkpoints, as the runtime reads them: the packaging itself lives in :mod:`hwm.training.package`
(a recipe's ``package`` stage runs in the training layer); this module keeps the runtime's import and the
``python -m hwm.runtime.checkpoints`` command working."""

from __future__ import annotations

from hwm.training.package import HALF_MIN_ELEMENTS, LIMIT_MB, MANIFEST, main, package, refresh, verify

__all__ = ["HALF_MIN_ELEMENTS", "LIMIT_MB", "MANIFEST", "main", "package", "refresh", "verify"]

if __name__ == "__main__":
    raise SystemExit(main())
