"""Logically synchronized datasets in the LeRobot v3 layout, written with pyarrow and PyAV.

    root/
      meta/info.json              features, fps, paths, counts (LeRobot v3 keys)
      meta/stats.json             per-feature mean/std/min/max/q01/q99
      meta/tasks.parquet          task_index <-> instruction
      meta/episodes/chunk-000/file-000.parquet   one row per episode (+ our: plan, outcome, ...)
      data/chunk-000/file-XXX.parquet            frames of episode XXX
      videos/<camera key>/chunk-000/file-XXX.mp4

Per frame, besides LeRobot's index columns, ``observation.state`` and ``action``: ``logic.state``
(canonical text of X_t), ``logic.action`` (a_{m+1}), ``logic.subtask_index`` (m),
``logic.keyframe`` (the terminal frame of subtask m: its image is the subgoal g_goal^{m+1}) and
``logic.subtask_done`` (the step's effect holds: the completion head's label).

Writing goes through a staging folder, one sub-folder per episode, finished by a ``done`` marker;
:func:`finalize` then lays out the final tree in episode order. A killed run resumes by skipping
finished episodes and never sees a half-written one.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hwm.data.normalize import compute_stats
from hwm.data.video import read_video, write_video
from hwm.errors import HwmError

CODEBASE_VERSION = "v3.0"
CHUNK_SIZE = 1000
CAMERAS = ("observation.images.agentview", "observation.images.wrist")
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
VECTOR_KEYS = ("observation.state", "action")
LOGIC_KEYS = ("logic.state", "logic.action", "logic.subtask_index", "logic.keyframe", "logic.subtask_done")


class DatasetError(HwmError):
    """A dataset file is missing, corrupted or inconsistent; the message names file and episode."""


@dataclass
class Episode:
    """One recorded episode, in memory, ready to be staged."""

    task_name: str
    instruction: str
    frames: dict[str, list] = field(default_factory=dict)  # column -> per-frame values
    images: dict[str, list[np.ndarray]] = field(default_factory=dict)  # camera key -> HWC uint8
    meta: dict = field(default_factory=dict)  # plan, success, q_score, seed, imperfect, ...

    def add(self, values: Mapping[str, object], images: Mapping[str, np.ndarray] | None = None) -> None:
        for k, v in values.items():
            self.frames.setdefault(k, []).append(v)
        for k, img in (images or {}).items():
            self.images.setdefault(k, []).append(np.asarray(img, dtype=np.uint8))

    def __len__(self) -> int:
        return len(next(iter(self.frames.values()), []))


def stage_episode(staging: Path, index: int, episode: Episode, fps: int) -> None:
    """Write one episode under ``staging/episode_XXXXXX`` and mark it done (atomic per episode)."""
    n = len(episode)
    if n == 0:
        raise ValueError("cannot stage an empty episode")
    for k, col in episode.frames.items():
        if len(col) != n:
            raise ValueError(f"column {k!r} has {len(col)} values for {n} frames")
    folder = staging / f"episode_{index:06d}"
    if folder.exists():
        shutil.rmtree(folder)  # a leftover from a killed run
    folder.mkdir(parents=True)
    table = {k: _column(k, v) for k, v in episode.frames.items()}
    pq.write_table(pa.table(table), folder / "frames.parquet")
    for key, imgs in episode.images.items():
        if len(imgs) != n:
            raise ValueError(f"camera {key!r} has {len(imgs)} frames for {n} frames")
        write_video(folder / f"{key}.mp4", np.stack(imgs), fps=fps)
    meta = {"task_name": episode.task_name, "instruction": episode.instruction, "length": n,
            "cameras": sorted(episode.images), **episode.meta}
    (folder / "episode.json").write_text(json.dumps(meta, indent=1))
    (folder / "done").write_text("")


def staged_episodes(staging: Path) -> list[int]:
    return sorted(int(p.parent.name.split("_")[1]) for p in staging.glob("episode_*/done"))


def _column(key: str, values: list) -> pa.Array:
    first = values[0]
    if isinstance(first, np.ndarray | list | tuple):
        arr = np.asarray(values, dtype=np.float32)
        return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), arr.shape[1])
    return pa.array(values)


def finalize(root: Path, staging: Path, fps: int, robot_type: str = "hwm_floating_gripper") -> dict:
    """Lay staged episodes out in the LeRobot v3 tree and write the meta files."""
    indices = staged_episodes(staging)
    if not indices:
        raise DatasetError(f"no finished episodes under {staging}")
    if indices != list(range(len(indices))):
        missing = sorted(set(range(indices[-1] + 1)) - set(indices))
        raise DatasetError(f"episodes {missing[:10]} are not finished yet; rerun generation to resume")
    tasks: dict[str, int] = {}
    ep_rows, vectors, offset = [], {k: [] for k in VECTOR_KEYS}, 0
    features: dict = {}
    for ep in indices:
        src = staging / f"episode_{ep:06d}"
        meta = json.loads((src / "episode.json").read_text())
        table = pq.read_table(src / "frames.parquet")
        n = table.num_rows
        task_index = tasks.setdefault(meta["instruction"], len(tasks))
        chunk, file = divmod(ep, CHUNK_SIZE)
        base = {
            "index": pa.array(np.arange(offset, offset + n, dtype=np.int64)),
            "episode_index": pa.array(np.full(n, ep, dtype=np.int64)),
            "frame_index": pa.array(np.arange(n, dtype=np.int64)),
            "timestamp": pa.array(np.arange(n, dtype=np.float32) / fps),
            "task_index": pa.array(np.full(n, task_index, dtype=np.int64)),
        }
        full = pa.table({**base, **{c: table[c] for c in table.column_names}})
        dest = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
        dest.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(full, dest)
        row = {
            "episode_index": ep, "tasks": [meta["instruction"]], "length": n,
            "data/chunk_index": chunk, "data/file_index": file,
            "dataset_from_index": offset, "dataset_to_index": offset + n,
        }
        for cam in meta["cameras"]:
            vdest = root / VIDEO_PATH.format(video_key=cam, chunk_index=chunk, file_index=file)
            vdest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / f"{cam}.mp4", vdest)
            row |= {f"videos/{cam}/chunk_index": chunk, f"videos/{cam}/file_index": file,
                    f"videos/{cam}/from_timestamp": 0.0, f"videos/{cam}/to_timestamp": n / fps}
        extra = {k: v for k, v in meta.items() if k not in ("instruction", "length", "cameras")}
        row["hwm"] = json.dumps(extra, sort_keys=True)
        ep_rows.append(row)
        for k in VECTOR_KEYS:
            if k in table.column_names:
                vectors[k].append(np.asarray(table[k].to_pylist(), dtype=np.float32))
        if not features:
            features = _features(full, meta["cameras"], fps)
        offset += n
    meta_dir = root / "meta"
    (meta_dir / "episodes/chunk-000").mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(ep_rows), meta_dir / "episodes/chunk-000/file-000.parquet")
    pq.write_table(
        pa.table({"task_index": list(tasks.values()), "task": list(tasks)}), meta_dir / "tasks.parquet"
    )
    stats = {k: compute_stats(np.concatenate(v)) for k, v in vectors.items() if v}
    (meta_dir / "stats.json").write_text(json.dumps(stats, indent=1))
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": robot_type,
        "total_episodes": len(indices), "total_frames": offset, "total_tasks": len(tasks),
        "chunks_size": CHUNK_SIZE, "fps": fps, "splits": {"train": f"0:{len(indices)}"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": features,
    }
    (meta_dir / "info.json").write_text(json.dumps(info, indent=1))
    return info


def _features(table: pa.Table, cameras: Sequence[str], fps: int) -> dict:
    feats: dict = {}
    for name in table.column_names:
        t = table.schema.field(name).type
        if pa.types.is_fixed_size_list(t):
            feats[name] = {"dtype": "float32", "shape": [t.list_size], "names": None}
        elif pa.types.is_string(t) or pa.types.is_large_string(t):
            feats[name] = {"dtype": "string", "shape": [1], "names": None}
        else:
            feats[name] = {"dtype": str(t.to_pandas_dtype().__name__), "shape": [1], "names": None}
    for cam in cameras:
        feats[cam] = {"dtype": "video", "shape": None, "names": ["height", "width", "channels"],
                      "info": {"video.fps": fps, "video.codec": "h264", "video.pix_fmt": "yuv420p"}}
    return feats


# ----------------------------------------------------------------------------- reading
class DatasetReader:
    """Random access to a dataset written by :func:`finalize`; errors name file and episode."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        info_path = self.root / "meta/info.json"
        if not info_path.is_file():
            raise DatasetError(f"{self.root} is not an hwm dataset: meta/info.json is missing")
        try:
            self.info = json.loads(info_path.read_text())
            self.stats = json.loads((self.root / "meta/stats.json").read_text())
        except (json.JSONDecodeError, FileNotFoundError) as err:
            raise DatasetError(f"{self.root}/meta: unreadable metadata: {err}") from None
        self.episodes = self._read_parquet(self.root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
        for ep in self.episodes:
            ep["hwm"] = json.loads(ep.get("hwm") or "{}")
        self.fps = int(self.info["fps"])
        self.cameras = [k for k, f in self.info["features"].items() if f["dtype"] == "video"]
        self._frames_cache: dict[int, pa.Table] = {}

    def __len__(self) -> int:
        return len(self.episodes)

    def _read_parquet(self, path: Path, episode: int | None = None) -> pa.Table:
        where = f" (episode {episode})" if episode is not None else ""
        if not path.is_file():
            raise DatasetError(f"missing file {path}{where}")
        try:
            return pq.read_table(path)
        except (pa.ArrowInvalid, OSError) as err:
            raise DatasetError(f"corrupted file {path}{where}: {err}") from None

    def frames(self, episode: int) -> pa.Table:
        """The per-frame table of one episode (cached)."""
        if episode not in self._frames_cache:
            ep = self.episodes[episode]
            path = self.root / self.info["data_path"].format(
                chunk_index=ep["data/chunk_index"], file_index=ep["data/file_index"])
            table = self._read_parquet(path, episode)
            if table.num_rows != ep["length"]:
                raise DatasetError(f"truncated file {path} (episode {episode}): "
                                   f"{table.num_rows} frames, expected {ep['length']}")
            if len(self._frames_cache) > 64:
                self._frames_cache.pop(next(iter(self._frames_cache)))
            self._frames_cache[episode] = table
        return self._frames_cache[episode]

    def video(self, episode: int, camera: str) -> np.ndarray:
        ep = self.episodes[episode]
        if camera not in self.cameras:
            raise DatasetError(f"no camera {camera!r} in {self.root} (has {self.cameras})")
        path = self.root / self.info["video_path"].format(
            video_key=camera, chunk_index=ep[f"videos/{camera}/chunk_index"],
            file_index=ep[f"videos/{camera}/file_index"])
        try:
            return read_video(path, expected_frames=ep["length"])
        except HwmError as err:
            raise DatasetError(f"{err} (episode {episode})") from None

    def column(self, episode: int, key: str) -> np.ndarray | list:
        table = self.frames(episode)
        if key not in table.column_names:
            raise DatasetError(f"episode {episode} has no column {key!r}")
        col = table[key]
        if pa.types.is_fixed_size_list(col.type):
            return np.asarray(col.to_pylist(), dtype=np.float32)
        return col.to_pylist()
