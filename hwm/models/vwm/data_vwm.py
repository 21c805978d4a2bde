"""Subtask samples for the visual world model, read from a dataset and its φ feature cache.

A subtask m of an episode spans the frames with ``logic.subtask_index == m``; its goal frame is the last
keyframe in it (the subgoal image g_goal^{m+1}; the last frame if none). One sample is
(obs frame t in the subtask, q_t, a_{m+1} = logic.action, X_{m+1} = logic.state at the goal frame,
f_goal = φ(goal frame)). At run time the model is queried at the subtask's first frame; in training
``first_frame_fraction`` of the samples use it and the rest a random frame of the subtask (augmentation:
more obs per goal).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hwm.data.lerobot_format import DatasetReader
from hwm.errors import HwmError
from hwm.models.encoder.features import FeatureCache, camera_key, default_cache_dir


@dataclass(frozen=True)
class Subtask:
    episode: int
    index: int  # m
    first: int  # first frame of subtask m (obs_m at query time)
    goal: int  # its goal keyframe
    action: str  # a_{m+1}
    state: str  # X_{m+1}: the logical state at the goal frame
    task: str


def subtasks(reader: DatasetReader, episodes: Sequence[int] | None = None) -> list[Subtask]:
    out = []
    for ep in episodes if episodes is not None else range(len(reader)):
        sub = np.asarray(reader.column(ep, "logic.subtask_index"))
        key = np.asarray(reader.column(ep, "logic.keyframe"), dtype=bool)
        act, st = reader.column(ep, "logic.action"), reader.column(ep, "logic.state")
        task = reader.episodes[ep]["hwm"].get("task_name", "")
        for m in np.unique(sub):
            frames = np.flatnonzero(sub == m)
            keys = frames[key[frames]]
            g = int(keys[-1] if len(keys) else frames[-1])
            out.append(Subtask(ep, int(m), int(frames[0]), g, act[frames[0]], st[g], task))
    return out


class SubtaskData:
    """Samples and batches for one dataset (features read from its cache)."""

    def __init__(self, dataset: str | Path, cache: str | Path | None = None, cameras: Sequence[str] = (),
                 goal_camera: str = "observation.images.agentview", episodes: Sequence[int] | None = None):
        self.reader = DatasetReader(dataset)
        self.cache = FeatureCache(cache if cache is not None else default_cache_dir(dataset))
        if len(self.cache) != len(self.reader):
            raise HwmError(f"feature cache {self.cache.path} has {len(self.cache)} episodes, the dataset "
                           f"{dataset} {len(self.reader)}")
        self.cameras = [camera_key(c) for c in cameras] or list(self.cache.cameras)
        self.goal_camera = camera_key(goal_camera)
        self.items = subtasks(self.reader, episodes)
        if not self.items:
            raise HwmError(f"no subtasks in {dataset}")
        self._q: dict[int, np.ndarray] = {}

    def q(self, ep: int) -> np.ndarray:
        if ep not in self._q:
            self._q[ep] = self.reader.column(ep, "observation.state")
        return self._q[ep]

    def obs(self, ep: int, t: int) -> torch.Tensor:
        return torch.stack([self.cache.tokens(ep, t, c) for c in self.cameras])  # (C, N, D)

    def goal(self, s: Subtask) -> torch.Tensor:
        return self.cache.tokens(s.episode, s.goal, self.goal_camera)

    def batch(self, items: Sequence[tuple[Subtask, int]], model) -> dict:
        return {
            "obs": torch.stack([self.obs(s.episode, t) for s, t in items]),
            "goal": torch.stack([self.goal(s) for s, _ in items]),
            "q": torch.as_tensor(np.stack([self.q(s.episode)[t] for s, t in items])),
            "text_ids": model.encode_text([s.action for s, _ in items], [s.state for s, _ in items]),
        }

    def sample_batches(self, batch_size: int, first_fraction: float, model, seed: int) -> Iterator[dict]:
        rng = np.random.default_rng(seed)
        while True:
            picks = rng.integers(len(self.items), size=batch_size)
            items = []
            for i in picks:
                s = self.items[i]
                t = s.first if rng.random() < first_fraction else int(rng.integers(s.first, s.goal + 1))
                items.append((s, t))
            yield self.batch(items, model)

    def stats(self, max_subtasks: int = 2000, seed: int = 0) -> dict[str, torch.Tensor]:
        """Per-dimension feature mean/std (all cameras), the std of z_goal - z_obs (goal camera), q mean/std."""
        rng = np.random.default_rng(seed)
        pick = rng.permutation(len(self.items))[:max_subtasks]
        feats, pairs = [], []
        for i in pick:
            s = self.items[i]
            feats.append(self.obs(s.episode, s.first).reshape(-1, self.cache.dim))
            pairs.append((self.cache.tokens(s.episode, s.first, self.goal_camera), self.goal(s)))
        f = torch.cat(feats)
        mean, std = f.mean(0), f.std(0).clamp(min=1e-4)
        delta = torch.cat([((g - mean) / std - (o - mean) / std) for o, g in pairs])
        qs = np.concatenate([self.q(ep) for ep in sorted({s.episode for s in self.items})])
        return {"feat_mean": mean, "feat_std": std, "delta_std": delta.std(0).clamp(min=1e-2),
                "q_mean": torch.as_tensor(qs.mean(0)), "q_std": torch.as_tensor(qs.std(0) + 1e-3)}
