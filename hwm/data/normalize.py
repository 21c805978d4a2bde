"""The normalization processor shared by training and serving.

Statistics live in the dataset (``meta/stats.json``) and are copied into every trained policy;
loading a policy with other statistics than it was trained with is an error, because mismatched
statistics are the most common reason pi0-style policies fail to reproduce their numbers.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from hwm.errors import HwmError

MODES = ("mean_std", "quantile", "identity")


def compute_stats(x: np.ndarray) -> dict[str, list[float]]:
    """Per-dimension mean/std/min/max/q01/q99 of an (N, D) array."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    return {
        "mean": x.mean(0).tolist(), "std": x.std(0).tolist(),
        "min": x.min(0).tolist(), "max": x.max(0).tolist(),
        "q01": np.quantile(x, 0.01, axis=0).tolist(), "q99": np.quantile(x, 0.99, axis=0).tolist(),
        "count": [int(x.shape[0])],
    }


@dataclass
class Normalizer:
    """Maps features to a standard range and back. ``quantile`` maps [q01, q99] to [-1, 1]."""

    stats: Mapping[str, Mapping[str, list[float]]]
    modes: Mapping[str, str]

    def __post_init__(self) -> None:
        for key, mode in self.modes.items():
            if mode not in MODES:
                raise HwmError(f"normalization mode for {key!r} must be one of {MODES}, got {mode!r}")
            if mode != "identity" and key not in self.stats:
                raise HwmError(
                    f"no normalization statistics for {key!r} (have {sorted(self.stats)}); "
                    "was the dataset's meta/stats.json written?"
                )

    def _params(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        s, mode = self.stats[key], self.modes[key]
        if mode == "mean_std":
            lo, scale = np.asarray(s["mean"]), np.maximum(np.asarray(s["std"]), 1e-6)
            return lo, scale
        q01, q99 = np.asarray(s["q01"]), np.asarray(s["q99"])
        return (q01 + q99) / 2, np.maximum((q99 - q01) / 2, 1e-6)

    def normalize(self, key: str, x):
        if self.modes.get(key, "identity") == "identity":
            return x
        center, scale = self._params(key)
        return (x - _like(center, x)) / _like(scale, x)

    def unnormalize(self, key: str, x):
        if self.modes.get(key, "identity") == "identity":
            return x
        center, scale = self._params(key)
        return x * _like(scale, x) + _like(center, x)

    def fingerprint(self) -> str:
        """A short hash of the statistics and modes, stored with a trained model."""
        blob = json.dumps({"stats": self.stats, "modes": self.modes}, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def to_dict(self) -> dict:
        return {"stats": {k: dict(v) for k, v in self.stats.items()}, "modes": dict(self.modes)}

    @classmethod
    def from_dict(cls, d: Mapping) -> Normalizer:
        return cls(d["stats"], d["modes"])


def _like(a: np.ndarray, x):
    try:
        import torch

        if isinstance(x, torch.Tensor):
            return torch.as_tensor(a, dtype=x.dtype, device=x.device)
    except ImportError:  # pragma: no cover - torch is a core dependency in practice
        pass
    return a.astype(np.asarray(x).dtype, copy=False)
