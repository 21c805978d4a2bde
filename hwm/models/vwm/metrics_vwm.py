"""Subgoal metrics shared by the training's validation and ``hwm eval vwm``."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def retrieval_hits(zp: torch.Tensor, zg: torch.Tensor, episodes: list[int]) -> list[bool]:
    """Retrieval top-1 per subtask: is prediction i (standardized, (N, T, D)) nearest by cosine to its own
    goal zg[i] among the goals of all subtasks of the same episode?"""
    by_ep: dict[int, list[int]] = {}
    for i, e in enumerate(episodes):
        by_ep.setdefault(e, []).append(i)
    hits = []
    for i, e in enumerate(episodes):
        cand = by_ep[e]
        sims = F.cosine_similarity(zp[i].flatten()[None], zg[cand].flatten(1))
        hits.append(cand[int(sims.argmax())] == i)
    return hits
