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

TARGET_KEY = "logic.target_position"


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
        self._target: dict[int, np.ndarray] = {}
        self._target_px: dict[int, np.ndarray] = {}
        self.has_target = TARGET_KEY in self.reader.info["features"]
        self._project = None
        if self.has_target:
            from hwm.sim.env import camera_projector

            self._project = camera_projector(self.reader.episodes[0]["hwm"].get("task", ""), self.goal_camera)

    def q(self, ep: int) -> np.ndarray:
        if ep not in self._q:
            self._q[ep] = self.reader.column(ep, "observation.state")
        return self._q[ep]

    def target(self, ep: int) -> np.ndarray:
        """World xyz of each frame's a_{m+1} first argument, minus the gripper's: (T, 3) metres."""
        if not self.has_target:
            raise HwmError(f"{self.reader.root} has no {TARGET_KEY} column (the grounding head's target): "
                           "regenerate it with `hwm data generate`, or train with --set grounding_weight=0")
        if ep not in self._target:
            q = np.asarray(self.q(ep), dtype=np.float32)
            self._target[ep] = np.asarray(self.reader.column(ep, TARGET_KEY), dtype=np.float32) - q[:, :3]
        return self._target[ep]

    def target_px(self, ep: int) -> np.ndarray | None:
        """The target in the goal camera's image, (T, 2) in [-1, 1]; None if it cannot be projected."""
        if self._project is None:
            return None
        if ep not in self._target_px:
            world = np.asarray(self.reader.column(ep, TARGET_KEY), dtype=np.float32)
            self._target_px[ep] = self._project(world, np.asarray(self.q(ep))).astype(np.float32)
        return self._target_px[ep]

    def obs(self, ep: int, t: int) -> torch.Tensor:
        return torch.stack([self.cache.tokens(ep, t, c) for c in self.cameras])  # (C, N, D)

    def goal(self, s: Subtask) -> torch.Tensor:
        return self.cache.tokens(s.episode, s.goal, self.goal_camera)

    @property
    def num_episodes(self) -> int:
        return len(self.reader)

    def batch(self, items: Sequence[tuple[Subtask, int]], model) -> dict:
        return _batch([(self, s, t) for s, t in items], model)

    def sample_batches(self, batch_size: int, first_fraction: float, model, seed: int) -> Iterator[dict]:
        return _sample_batches([(self, s) for s in self.items], batch_size, first_fraction, model, seed)

    def stats(self, max_subtasks: int = 2000, seed: int = 0) -> dict[str, torch.Tensor]:
        return _stats([(self, s) for s in self.items], max_subtasks, seed)


class SubtaskMix:
    """Several datasets (each with its own φ cache from the same encoder) sampled as one."""

    def __init__(self, parts: Sequence[SubtaskData]):
        if not parts:
            raise HwmError("SubtaskMix needs at least one dataset")
        first = parts[0].cache
        for p in parts[1:]:
            if (p.cache.dim, p.cache.num_tokens) != (first.dim, first.num_tokens) or \
                    p.cache.meta.get("encoder_sha256") != first.meta.get("encoder_sha256"):
                raise HwmError(f"feature caches {first.path} and {p.cache.path} come from different encoders")
        self.parts = list(parts)
        self.cache = first
        self.pairs = [(p, s) for p in self.parts for s in p.items]
        self.items = [s for _, s in self.pairs]

    @property
    def num_episodes(self) -> int:
        return sum(p.num_episodes for p in self.parts)

    def sample_batches(self, batch_size: int, first_fraction: float, model, seed: int) -> Iterator[dict]:
        return _sample_batches(self.pairs, batch_size, first_fraction, model, seed)

    def stats(self, max_subtasks: int = 2000, seed: int = 0) -> dict[str, torch.Tensor]:
        return _stats(self.pairs, max_subtasks, seed)


def _batch(samples: Sequence[tuple[SubtaskData, Subtask, int]], model) -> dict:
    out = {
        "obs": torch.stack([d.obs(s.episode, t) for d, s, t in samples]),
        "goal": torch.stack([d.goal(s) for d, s, _ in samples]),
        "q": torch.as_tensor(np.stack([d.q(s.episode)[t] for d, s, t in samples])),
        "text_ids": model.encode_text([s.action for _, s, _ in samples], [s.state for _, s, _ in samples]),
    }
    if all(d.has_target for d, _, _ in samples):  # the grounding head's target (the loss says if it is missing)
        out["target"] = torch.as_tensor(np.stack([d.target(s.episode)[t] for d, s, t in samples]))
        px = [d.target_px(s.episode) for d, s, _ in samples]
        if all(p is not None for p in px):
            out["target_px"] = torch.as_tensor(np.stack([p[t] for p, (_, _, t) in zip(px, samples, strict=True)]))
    return out


def _sample_batches(pairs: Sequence[tuple[SubtaskData, Subtask]], batch_size: int, first_fraction: float,
                    model, seed: int) -> Iterator[dict]:
    rng = np.random.default_rng(seed)
    while True:
        samples = []
        for i in rng.integers(len(pairs), size=batch_size):
            d, s = pairs[i]
            t = s.first if rng.random() < first_fraction else int(rng.integers(s.first, s.goal + 1))
            samples.append((d, s, t))
        yield _batch(samples, model)


def _stats(pairs: Sequence[tuple[SubtaskData, Subtask]], max_subtasks: int, seed: int) -> dict[str, torch.Tensor]:
    """Per-dimension feature mean/std (all cameras), the std of z_goal - z_obs (goal camera), q mean/std."""
    rng = np.random.default_rng(seed)
    feats, obs_goal = [], []
    for i in rng.permutation(len(pairs))[:max_subtasks]:
        d, s = pairs[i]
        feats.append(d.obs(s.episode, s.first).reshape(-1, d.cache.dim))
        obs_goal.append((d.cache.tokens(s.episode, s.first, d.goal_camera), d.goal(s)))
    f = torch.cat(feats)
    mean, std = f.mean(0), f.std(0).clamp(min=1e-4)
    delta = torch.cat([((g - mean) / std - (o - mean) / std) for o, g in obs_goal])
    episodes = {(id(d), s.episode): d for d, s in pairs}
    qs = np.concatenate([d.q(ep) for (_, ep), d in episodes.items()])
    return {"feat_mean": mean, "feat_std": std, "delta_std": delta.std(0).clamp(min=1e-2),
            "q_mean": torch.as_tensor(qs.mean(0)), "q_std": torch.as_tensor(qs.std(0) + 1e-3)}
