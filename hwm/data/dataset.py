"""A PyTorch ``Dataset`` of training windows over a synchronized dataset.

Item ``i`` is frame t of some episode: both camera images at t (CHW float in [0, 1]), the
normalized state q_t, the normalized action chunk a_t..a_{t+k-1} (padded past the episode end,
with ``action_is_pad``), the subtask's goal keyframe images (g_goal^{m+1}: the terminal frame of
the current subtask), and the logical labels. The same :class:`Normalizer` serves training and
serving.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from hwm.data.lerobot_format import CAMERAS, DatasetReader
from hwm.data.normalize import Normalizer

DEFAULT_MODES = {"observation.state": "mean_std", "action": "quantile"}


class SyncWindowDataset(Dataset):
    def __init__(
        self,
        root: str | Path | DatasetReader,
        chunk_size: int = 10,
        cameras: tuple[str, ...] = CAMERAS,
        normalizer: Normalizer | None = None,
        episodes: list[int] | None = None,
        video_cache: int = 16,
    ):
        self.reader = root if isinstance(root, DatasetReader) else DatasetReader(root)
        self.chunk_size = chunk_size
        self.cameras = tuple(c for c in cameras if c in self.reader.cameras)
        self.normalizer = normalizer or Normalizer(self.reader.stats, DEFAULT_MODES)
        self.episodes = list(range(len(self.reader))) if episodes is None else list(episodes)
        self.index: list[tuple[int, int]] = [
            (ep, t) for ep in self.episodes for t in range(self.reader.episodes[ep]["length"])
        ]
        self._videos: OrderedDict[tuple[int, str], np.ndarray] = OrderedDict()
        self._video_cache = video_cache
        self._labels: dict[int, dict] = {}

    def __len__(self) -> int:
        return len(self.index)

    def _video(self, ep: int, cam: str) -> np.ndarray:
        key = (ep, cam)
        if key not in self._videos:
            self._videos[key] = self.reader.video(ep, cam)
            if len(self._videos) > self._video_cache:
                self._videos.popitem(last=False)
        self._videos.move_to_end(key)
        return self._videos[key]

    def _episode(self, ep: int) -> dict:
        if ep not in self._labels:
            r = self.reader
            sub = np.asarray(r.column(ep, "logic.subtask_index"))
            key = np.asarray(r.column(ep, "logic.keyframe"), dtype=bool)
            # The goal keyframe of each frame: the last keyframe of its subtask (or the last frame).
            goal = np.empty(len(sub), dtype=np.int64)
            for m in np.unique(sub):
                frames = np.flatnonzero(sub == m)
                keys = frames[key[frames]]
                goal[frames] = keys[-1] if len(keys) else frames[-1]
            self._labels[ep] = {
                "state": r.column(ep, "observation.state"), "action": r.column(ep, "action"),
                "subtask": sub, "goal": goal, "logic_state": r.column(ep, "logic.state"),
                "logic_action": r.column(ep, "logic.action"),
                "done": np.asarray(r.column(ep, "logic.subtask_done"), dtype=bool),
                "instruction": r.episodes[ep]["tasks"][0],
            }
        return self._labels[ep]

    def __getitem__(self, i: int) -> dict:
        ep, t = self.index[i]
        e = self._episode(ep)
        n = len(e["action"])
        idx = np.arange(t, t + self.chunk_size)
        pad = idx >= n
        actions = e["action"][np.minimum(idx, n - 1)]
        norm = self.normalizer
        item = {
            "observation.state": torch.as_tensor(norm.normalize("observation.state", e["state"][t])),
            "action": torch.as_tensor(norm.normalize("action", actions)),
            "action_is_pad": torch.as_tensor(pad),
            "logic.state": e["logic_state"][t],
            "logic.action": e["logic_action"][t],
            "logic.subtask_index": int(e["subtask"][t]),
            "logic.subtask_done": bool(e["done"][t]),
            "task.instruction": e["instruction"],
            "episode_index": ep,
            "frame_index": t,
        }
        g = int(e["goal"][t])
        for cam in self.cameras:
            video = self._video(ep, cam)
            item[cam] = _chw(video[t])
            item["goal." + cam.removeprefix("observation.")] = _chw(video[g])
        return item


def _chw(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).float().div_(255.0)
