"""Adapters from the trained components to the runtime's protocols (:mod:`hwm.runtime.components`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hwm.logic.codec import format_atom, parse_atom
from hwm.logic.core import Atom, Problem


class LearnedStateEstimator:
    """The tiny state classifier on φ features (or the VLM adapter): the image gives the initial state."""

    def __init__(self, folder: str | Path, encoder: str | Path | None = None):
        from hwm.models.state.modeling_state import StateEstimator

        self.model = StateEstimator.load(folder, encoder)

    def estimate(self, obs: dict[str, np.ndarray], problem: Problem, env: Any) -> frozenset[Atom]:
        candidates = sorted(format_atom(a) for a in problem.candidate_atoms())
        images = {cam: obs[f"observation.images.{cam}"] for cam in self.model.classifier.cfg.cameras}
        est = self.model.estimate(images, obs["observation.state"], candidates)
        return frozenset(parse_atom(a, problem) for a in est.atoms)
