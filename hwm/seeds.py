"""Disjoint seed ranges, so that "held out" is checkable (docs/architecture.md).

Data generation and training draw from TRAIN, model selection from VALID, benchmark evaluation
from EVAL, and unit tests from TEST. :func:`check_range` refuses a seed outside its range.
"""

from __future__ import annotations

import numbers

from hwm.errors import HwmError

TRAIN = range(0, 1_000_000)
VALID = range(1_000_000, 2_000_000)
EVAL = range(2_000_000, 3_000_000)
TEST = range(9_000_000, 10_000_000)
RANGES = {"train": TRAIN, "valid": VALID, "eval": EVAL, "test": TEST}


class SeedError(HwmError, ValueError):
    """A seed outside its split's range, or an unknown split (also a ValueError, as check_range raised before)."""


def check_range(seed: int, split: str) -> int:
    """``seed`` when it lies in the range of ``split`` (train, valid, eval, test); a SeedError otherwise."""
    if split not in RANGES:
        raise SeedError(f"unknown seed split {split!r}; choose from {', '.join(RANGES)}")
    if not isinstance(seed, numbers.Integral) or isinstance(seed, bool):
        raise SeedError(f"a seed is a whole number, got {seed!r}")
    r = RANGES[split]
    if seed not in r:
        raise SeedError(f"seed {seed} is outside the {split} range [{r.start}, {r.stop})")
    return int(seed)
