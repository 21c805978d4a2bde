"""Disjoint seed ranges, so that "held out" is checkable (docs/architecture.md).

Data generation and training draw from TRAIN, model selection from VALID, benchmark evaluation
from EVAL, and unit tests from TEST. :func:`check_range` refuses a seed outside its range.
"""

from __future__ import annotations

TRAIN = range(0, 1_000_000)
VALID = range(1_000_000, 2_000_000)
EVAL = range(2_000_000, 3_000_000)
TEST = range(9_000_000, 10_000_000)
RANGES = {"train": TRAIN, "valid": VALID, "eval": EVAL, "test": TEST}


def check_range(seed: int, split: str) -> int:
    r = RANGES[split]
    if seed not in r:
        raise ValueError(f"seed {seed} is outside the {split} range [{r.start}, {r.stop})")
    return seed
