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

from hwm.data.video import read_video, write_video
from hwm.errors import HwmError
from hwm.fileio import atomic_path, atomic_write_json

CODEBASE_VERSION = "v3.0"
CHUNK_SIZE = 1000
CAMERAS = ("observation.images.agentview", "observation.images.wrist")
# The community's LIBERO datasets in LeRobot format (HuggingFaceVLA/libero, lerobot/libero_*_image, and ours with
# --backend libero) name the two cameras their way and hold LIBERO's render turned by 180 degrees, which is the
# env's upright view mirrored left to right. A reader presents them under the env's camera names and view, so that
# a model trained on them reads what hwm/Libero-v0 shows it.
COMMUNITY_CAMERAS = {"observation.images.image": "observation.images.agentview",
                     "observation.images.wrist_image": "observation.images.wrist"}
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
VECTOR_KEYS = ("observation.state", "action")
LEROBOT_INDEX_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")  # LeRobot's own columns
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
DATA_FILES_SIZE_IN_MB = 100  # LeRobot's file-size limits (info.json); our files hold one episode each
VIDEO_FILES_SIZE_IN_MB = 200
PANDAS_INDEX_COLUMN = "__index_level_0__"
PANDAS_VERSION = "2.3.3"  # recorded in tasks.parquet's pandas metadata (pandas itself is not needed)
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
    with atomic_path(folder / "frames.parquet", keep_suffix=False) as tmp:
        pq.write_table(pa.table(table), tmp)
    for key, imgs in episode.images.items():
        if len(imgs) != n:
            raise ValueError(f"camera {key!r} has {len(imgs)} frames for {n} frames")
        write_video(folder / f"{key}.mp4", np.stack(imgs), fps=fps)
    # The image statistics' pixel counts, from the encoded video as `hwm data upgrade` reads it, here
    # in the worker rather than serially in finalize.
    counts = {key: video_histogram(folder / f"{key}.mp4", n) for key in episode.images}
    with atomic_path(folder / "image_counts.npz") as tmp:  # np.savez appends .npz to other names
        np.savez(tmp, **{k: c for k, (c, _) in counts.items()},
                 **{f"{k}#frames": np.int64(f) for k, (_, f) in counts.items()})
    meta = {"task_name": episode.task_name, "instruction": episode.instruction, "length": n,
            "cameras": sorted(episode.images), **episode.meta}
    atomic_write_json(folder / "episode.json", meta)
    (folder / "done").write_text("")  # last: only a complete episode is marked done


def staged_episodes(staging: Path) -> list[int]:
    return sorted(int(p.parent.name.split("_")[1]) for p in staging.glob("episode_*/done"))


def _column(key: str, values: list) -> pa.Array:
    first = values[0]
    if isinstance(first, np.ndarray | list | tuple):
        arr = np.asarray(values, dtype=np.float32)
        return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), arr.shape[1])
    return pa.array(values)


def finalize(root: Path, staging: Path, fps: int, robot_type: str = "hwm_floating_gripper",
             feature_names: Mapping[str, Sequence[str]] | None = None) -> dict:
    """Lay staged episodes out in the LeRobot v3 tree and write the meta files.

    ``feature_names``: per vector feature, the names of its dimensions (info.json's ``names``; else null)."""
    indices = staged_episodes(staging)
    if not indices:
        raise DatasetError(f"no finished episodes under {staging}")
    if indices != list(range(len(indices))):
        missing = sorted(set(range(indices[-1] + 1)) - set(indices))
        raise DatasetError(f"episodes {missing[:10]} are not finished yet; rerun generation to resume")
    tasks: dict[str, int] = {}
    ep_rows, offset, image_counts = [], 0, {}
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
        with atomic_path(dest, keep_suffix=False) as tmp:
            pq.write_table(full, tmp)
        row = {
            "episode_index": ep, "tasks": [meta["instruction"]], "length": n,
            "data/chunk_index": chunk, "data/file_index": file,
            "dataset_from_index": offset, "dataset_to_index": offset + n,
        }
        for cam in meta["cameras"]:
            vdest = root / VIDEO_PATH.format(video_key=cam, chunk_index=chunk, file_index=file)
            with atomic_path(vdest, keep_suffix=False) as tmp:
                shutil.copyfile(src / f"{cam}.mp4", tmp)
            if (src / "image_counts.npz").is_file():
                with np.load(src / "image_counts.npz") as z:
                    if cam in z:
                        image_counts[ep, cam] = (z[cam], int(z[f"{cam}#frames"]))
            row |= {f"videos/{cam}/chunk_index": chunk, f"videos/{cam}/file_index": file,
                    f"videos/{cam}/from_timestamp": 0.0, f"videos/{cam}/to_timestamp": n / fps}
        extra = {k: v for k, v in meta.items() if k not in ("instruction", "length", "cameras")}
        row["hwm"] = json.dumps(extra, sort_keys=True)
        ep_rows.append(row)
        offset += n
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": robot_type, "fps": fps,
            "data_path": DATA_PATH, "video_path": VIDEO_PATH,
            "features": {k: {"names": list(v)} for k, v in (feature_names or {}).items()}}
    return write_metadata(root, info, ep_rows, list(tasks), image_counts)


# ----------------------------------------------------------------------------- metadata
def write_metadata(root: Path, info: Mapping, ep_rows: Sequence[Mapping], tasks: Sequence[str],
                   image_counts: Mapping | None = None) -> dict:
    """Write ``meta/{info.json, tasks.parquet, stats.json, episodes/...}`` as LeRobot v3 writes them.

    ``info`` gives ``fps``, ``robot_type``, ``data_path``, ``video_path`` (and any extra keys to keep), and
    optionally ``features`` whose ``names`` are kept (the features themselves are read from the data files);
    ``ep_rows`` one row per episode with its data and video locations (``stats/*`` and
    ``meta/episodes/*`` columns are recomputed); ``tasks`` the instructions in task-index order.
    Statistics come from the data files and from frames sampled out of the videos. Everything is
    computed before the first file is written, so an unreadable input leaves the metadata as it was.
    ``image_counts`` may hold :func:`video_histogram` results by (episode, camera) already computed.
    """
    root = Path(root)
    fps = int(info["fps"])
    data_path, video_path = info.get("data_path", DATA_PATH), info.get("video_path", VIDEO_PATH)
    rows = [{k: v for k, v in r.items() if not k.startswith(("stats/", "meta/episodes/"))} for r in ep_rows]
    cameras = sorted({k.split("/")[1] for r in rows for k in r
                      if k.startswith("videos/") and k.endswith("/chunk_index")})
    features: dict = {}
    columns: dict[str, list[np.ndarray]] = {}
    hists: dict[str, list] = {cam: [] for cam in cameras}
    for row in rows:
        ep = int(row["episode_index"])
        path = root / data_path.format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"])
        table = _read_table(path, ep)
        if table.num_rows != row["length"]:
            raise DatasetError(f"truncated file {path} (episode {ep}): {table.num_rows} frames, "
                               f"expected {row['length']}")
        if not features:
            features = _features(table)
        ep_stats = {}
        for name, ft in features.items():
            if ft["dtype"] == "string":
                continue
            if name not in table.column_names:
                raise DatasetError(f"{path} (episode {ep}) has no column {name!r} (the first episode has it)")
            x = _numeric(table[name])
            columns.setdefault(name, []).append(x)
            ep_stats[name] = feature_stats(x)
        for cam in cameras:
            vpath = root / video_path.format(video_key=cam, chunk_index=row[f"videos/{cam}/chunk_index"],
                                             file_index=row[f"videos/{cam}/file_index"])
            hist = (image_counts or {}).get((ep, cam)) or video_histogram(vpath, int(row["length"]), ep)
            hists[cam].append(hist)
            ep_stats[cam] = image_stats(*hist)
        for name, st in ep_stats.items():
            for k, v in st.items():
                row[f"stats/{name}/{k}"] = v
        row["meta/episodes/chunk_index"], row["meta/episodes/file_index"] = 0, 0
    first = rows[0]
    for cam in cameras:
        vpath = root / video_path.format(video_key=cam, chunk_index=first[f"videos/{cam}/chunk_index"],
                                         file_index=first[f"videos/{cam}/file_index"])
        vinfo = video_info(vpath)
        features[cam] = {"dtype": "video", "shape": [vinfo["video.height"], vinfo["video.width"],
                                                     vinfo["video.channels"]],
                         "names": ["height", "width", "channels"], "info": vinfo}
    for name, given in (info.get("features") or {}).items():
        if name in features and isinstance(given, dict) and given.get("names") and features[name]["dtype"] != "video":
            features[name]["names"] = given["names"]
    features = {**{k: v for k, v in features.items() if k not in LEROBOT_INDEX_KEYS},
                **{k: features[k] for k in LEROBOT_INDEX_KEYS if k in features}}
    stats = {name: feature_stats(np.concatenate(parts)) for name, parts in columns.items()}
    for cam in cameras:
        counts = np.sum([h for h, _ in hists[cam]], axis=0)
        stats[cam] = image_stats(counts, sum(n for _, n in hists[cam]))
    stats = {k: stats[k] for k in features if k in stats}
    total = int(sum(r["length"] for r in rows))
    new_info = {
        "codebase_version": info.get("codebase_version", CODEBASE_VERSION), "robot_type": info.get("robot_type"),
        "total_episodes": len(rows), "total_frames": total, "total_tasks": len(tasks),
        "chunks_size": info.get("chunks_size", CHUNK_SIZE),
        "data_files_size_in_mb": info.get("data_files_size_in_mb", DATA_FILES_SIZE_IN_MB),
        "video_files_size_in_mb": info.get("video_files_size_in_mb", VIDEO_FILES_SIZE_IN_MB),
        "fps": fps, "splits": {"train": f"0:{len(rows)}"},
        "data_path": data_path, "video_path": video_path if cameras else None, "features": features,
    }
    new_info |= {k: v for k, v in info.items() if k not in new_info}
    episodes_table = pa.Table.from_pylist(rows)
    tasks_table = tasks_table_lerobot(tasks)
    meta_dir = root / "meta"
    with atomic_path(meta_dir / "episodes/chunk-000/file-000.parquet", keep_suffix=False) as tmp:
        pq.write_table(episodes_table, tmp)
    with atomic_path(meta_dir / "tasks.parquet", keep_suffix=False) as tmp:
        pq.write_table(tasks_table, tmp)
    atomic_write_json(meta_dir / "stats.json", stats, indent=4, ensure_ascii=False)
    atomic_write_json(meta_dir / "info.json", new_info, indent=4, ensure_ascii=False)  # last: it is read first
    return new_info


def _read_table(path: Path, episode: int | None = None) -> pa.Table:
    where = f" (episode {episode})" if episode is not None else ""
    if not path.is_file():
        raise DatasetError(f"missing file {path}{where}")
    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as err:
        raise DatasetError(f"corrupted file {path}{where}: {_one_line(err)}") from None


def _one_line(err: Exception) -> str:
    text = (getattr(err, "strerror", None) or str(err)).strip()  # PyAV's strerror leaves out the path
    return text.splitlines()[0] if text else type(err).__name__


def _numeric(col: pa.ChunkedArray) -> np.ndarray:
    """A numeric column as float64 (N,) or (N, D): LeRobot keeps statistics of every non-string feature."""
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        return np.asarray(col.to_pylist(), dtype=np.float64)
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)


def feature_stats(x: np.ndarray) -> dict[str, list]:
    """LeRobot's statistics of one feature over frames: min, max, mean, std, count and the quantiles
    q01, q10, q50, q90, q99, per dimension (a scalar feature gets lists of length 1).

    Min, max, mean and std are those LeRobot computes (it pools episodes by count); the quantiles are
    exact over the frames given (LeRobot averages per-episode histogram estimates).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    out: dict[str, list] = {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(),
                            "std": x.std(0).tolist(), "count": [int(x.shape[0])]}
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = np.quantile(x, q, axis=0).tolist()
    return out


def sample_frame_indices(n: int) -> list[int]:
    """The frames LeRobot samples from an episode of n frames for image statistics: all of them up to
    100, then n**0.75 of them (at most 10,000), evenly spaced, first and last included."""
    count = max(min(n, 100), min(int(n**0.75), 10_000))
    return np.round(np.linspace(0, n - 1, count)).astype(int).tolist()


def video_histogram(path: Path, n_frames: int, episode: int | None = None) -> tuple[np.ndarray, int]:
    """Per-channel counts of the 256 pixel values over the sampled frames of one episode's video:
    ((3, 256) int64, number of frames sampled). Frames larger than 300 px are strided down as LeRobot does."""
    where = f" (episode {episode})" if episode is not None else ""
    try:
        frames = read_video(path, expected_frames=n_frames)
    except HwmError as err:
        raise DatasetError(f"{err}{where}") from None
    picked = frames[sample_frame_indices(len(frames))]
    h, w = picked.shape[1:3]
    if max(h, w) >= 300:
        step = int(w / 150) if w > h else int(h / 150)
        picked = picked[:, ::step, ::step]
    counts = np.stack([np.bincount(picked[..., c].ravel(), minlength=256) for c in range(3)]).astype(np.int64)
    return counts, len(picked)


def image_stats(counts: np.ndarray, frames: int) -> dict[str, list]:
    """LeRobot's image statistics from per-channel value counts: per channel, in [0, 1], shape [3, 1, 1];
    ``count`` is the number of frames sampled."""
    counts = np.asarray(counts, dtype=np.int64)
    values = np.arange(256, dtype=np.float64)
    total = counts.sum(1)
    cum = np.cumsum(counts, 1)
    mean = (counts * values).sum(1) / total
    std = np.sqrt((counts * (values - mean[:, None]) ** 2).sum(1) / total)

    def at(c: int, k: int) -> float:  # the k-th smallest value of channel c
        return float(np.searchsorted(cum[c], k, side="right"))

    def quantile(q: float) -> list[float]:
        out = []
        for c in range(3):
            pos = q * (total[c] - 1)
            lo, frac = int(np.floor(pos)), pos - np.floor(pos)
            a, b = at(c, lo), at(c, min(lo + 1, int(total[c]) - 1))
            out.append(a + frac * (b - a))
        return out

    lo = [float(np.flatnonzero(counts[c])[0]) for c in range(3)]
    hi = [float(np.flatnonzero(counts[c])[-1]) for c in range(3)]

    def chw(v) -> list:
        return [[[float(x) / 255.0]] for x in v]

    out = {"min": chw(lo), "max": chw(hi), "mean": chw(mean), "std": chw(std), "count": [int(frames)]}
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = chw(quantile(q))
    return out


def video_info(path: Path) -> dict:
    """The ``info`` block LeRobot keeps for a video feature, read from the file's first video stream."""
    import av

    if not path.is_file():
        raise DatasetError(f"video file missing: {path}")
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise DatasetError(f"corrupted video file {path}: no video stream")
            s = container.streams.video[0]
            pix_fmt = s.pix_fmt or s.codec_context.pix_fmt
            info = {"video.height": s.height, "video.width": s.width, "video.codec": s.codec.canonical_name,
                    "video.pix_fmt": pix_fmt, "video.is_depth_map": False, "video.fps": int(s.base_rate),
                    "video.channels": _pixel_channels(pix_fmt)}
            info["has_audio"] = bool(container.streams.audio)
    except av.error.FFmpegError as err:
        raise DatasetError(f"corrupted video file {path}: {_one_line(err)}") from None
    return info


def _pixel_channels(pix_fmt: str) -> int:
    if any(k in pix_fmt for k in ("gray", "depth", "monochrome")):
        return 1
    return 4 if ("rgba" in pix_fmt or "yuva" in pix_fmt) else 3


def tasks_table_lerobot(tasks: Sequence[str]) -> pa.Table:
    """``meta/tasks.parquet`` as LeRobot writes it (pandas): column ``task_index``, the task text as the
    table's unnamed index (stored as column ``__index_level_0__`` with pandas metadata)."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                      PANDAS_INDEX_COLUMN: pa.array(list(tasks), pa.string())})
    pandas_meta = {
        "index_columns": [PANDAS_INDEX_COLUMN],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
             "metadata": None},
            {"name": None, "field_name": PANDAS_INDEX_COLUMN, "pandas_type": "unicode", "numpy_type": "object",
             "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": PANDAS_VERSION,
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def read_tasks(path: Path) -> dict[int, str]:
    """task_index -> instruction from ``meta/tasks.parquet`` in any of the layouts met: LeRobot's (the
    text is the pandas index: column ``__index_level_0__``, or a column the pandas metadata names as the
    index) or ours before 0.2 (a ``task`` column)."""
    table = _read_table(path)
    names = table.column_names
    text_col = None
    meta = (table.schema.metadata or {}).get(b"pandas")
    if meta:
        try:
            index_cols = [c for c in json.loads(meta).get("index_columns", []) if isinstance(c, str)]
        except (json.JSONDecodeError, AttributeError):
            index_cols = []
        text_col = next((c for c in index_cols if c in names and c != "task_index"), None)
    if text_col is None:
        text_col = next((c for c in (PANDAS_INDEX_COLUMN, "task") if c in names), None)
    if text_col is None or "task_index" not in names:
        raise DatasetError(f"{path}: no task text (expected the task as the table's index, or a 'task' column) "
                           f"or no task_index column; has {names}")
    return dict(zip((int(i) for i in table["task_index"].to_pylist()), table[text_col].to_pylist(), strict=True))


def _features(table: pa.Table) -> dict:
    feats: dict = {}
    for name in table.column_names:
        t = table.schema.field(name).type
        if pa.types.is_fixed_size_list(t):
            feats[name] = {"dtype": _dtype(t.value_type), "shape": [t.list_size], "names": None}
        else:
            feats[name] = {"dtype": _dtype(t), "shape": [1], "names": None}
    return feats


def _dtype(t: pa.DataType) -> str:
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return "string"
    return str(t.to_pandas_dtype().__name__)


# ----------------------------------------------------------------------------- reading
INFO_KEYS = ("fps", "features", "data_path", "total_episodes", "total_frames")


def _count(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


# The fields of info.json that readers compute with, typed: a wrong one is one line naming it, not a traceback.
INFO_TYPES = {
    "fps": (lambda v: _count(v) and v > 0, "a positive integer (frames per second)"),
    "total_episodes": (_count, "a non-negative integer"),
    "total_frames": (_count, "a non-negative integer"),
    "total_tasks": (_count, "a non-negative integer"),
    "chunks_size": (lambda v: _count(v) and v > 0, "a positive integer"),
    "data_path": (lambda v: isinstance(v, str) and "{" in v, "a path template such as " + json.dumps(DATA_PATH)),
    "video_path": (lambda v: v is None or (isinstance(v, str) and "{" in v),
                   "null or a path template such as " + json.dumps(VIDEO_PATH)),
    "features": (lambda v: isinstance(v, dict), "an object mapping each feature to its description"),
}


def load_info(root: Path) -> dict:
    """``meta/info.json``, checked: a :class:`DatasetError` names the file and what is wrong."""
    path = Path(root) / "meta/info.json"
    if not path.is_file():
        raise DatasetError(f"{root} is not an hwm dataset: meta/info.json is missing")
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path}: malformed JSON: {_one_line(err)}") from None
    if not isinstance(info, dict):
        raise DatasetError(f"{path}: expected a JSON object, found {type(info).__name__}")
    missing = [k for k in INFO_KEYS if k not in info]
    if missing:
        raise DatasetError(f"{path}: missing key(s) {missing}")
    for key, (check, want) in INFO_TYPES.items():
        if key in info and not check(info[key]):
            raise DatasetError(f"{path}: field {key!r} must be {want}, got {json.dumps(info[key])}")
    if not isinstance(info["features"], dict) or not all(
            isinstance(f, dict) and "dtype" in f for f in info["features"].values()):
        raise DatasetError(f"{path}: 'features' must map each feature to an object with a 'dtype'")
    if any(f["dtype"] == "video" for f in info["features"].values()) and not info.get("video_path"):
        raise DatasetError(f"{path}: video features but no 'video_path'")
    return info


def load_stats(root: Path, features: Mapping) -> dict:
    """``meta/stats.json``, checked against the features (extra or wrongly shaped statistics are an
    error; statistics missing for a feature are not: :func:`hwm.data.upgrade.check_layout` reports them)."""
    path = Path(root) / "meta/stats.json"
    if not path.is_file():
        raise DatasetError(f"{path} is missing (run `hwm data upgrade {root}`)")
    try:
        stats = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path}: malformed JSON: {_one_line(err)}") from None
    problems = stats_problems(stats, features)
    if problems:
        raise DatasetError(f"{path} does not match the features of meta/info.json: {problems[0]}"
                           + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))
    return stats


def stats_problems(stats, features: Mapping) -> list[str]:
    """What in a stats mapping contradicts the features: unknown features, wrong shapes."""
    if not isinstance(stats, dict):
        return [f"expected a JSON object, found {type(stats).__name__}"]
    out = []
    for name, st in stats.items():
        ft = features.get(name)
        if ft is None:
            out.append(f"statistics for {name!r}, which is not a feature")
            continue
        if not isinstance(st, dict):
            out.append(f"{name!r}: expected an object of statistics")
            continue
        if ft["dtype"] == "string":
            out.append(f"statistics for the string feature {name!r}")
            continue
        if ft["dtype"] in ("video", "image"):
            want = (3, 1, 1)
        elif isinstance(ft.get("shape"), list | tuple) and ft["shape"]:
            want = tuple(int(d) for d in ft["shape"])
        else:
            continue
        for k, v in st.items():
            try:
                shape = np.asarray(v, dtype=np.float64).shape
            except (TypeError, ValueError):
                out.append(f"{name!r} {k!r} is not numeric")
                continue
            expect = (1,) if k == "count" else want
            if shape != expect:
                out.append(f"{name!r} {k!r} has shape {list(shape)}, the feature needs {list(expect)}")
    return out


class DatasetReader:
    """Random access to a dataset written by :func:`finalize`; errors name file and episode."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.info = load_info(self.root)
        self.stats = load_stats(self.root, self.info["features"])
        episodes = self._read_parquet(self.root / "meta/episodes/chunk-000/file-000.parquet")
        for name in ("episode_index", "length", "data/chunk_index", "data/file_index", "tasks"):
            if name not in episodes.column_names:
                raise DatasetError(f"{self.root}/meta/episodes/chunk-000/file-000.parquet: no column {name!r}")
        self.episodes = episodes.select([c for c in episodes.column_names if not c.startswith("stats/")]).to_pylist()
        for ep in self.episodes:
            try:
                ep["hwm"] = json.loads(ep.get("hwm") or "{}")
            except json.JSONDecodeError:
                raise DatasetError(f"{self.root}/meta/episodes/chunk-000/file-000.parquet: episode "
                                   f"{ep['episode_index']} has a malformed 'hwm' column") from None
        self.fps = int(self.info["fps"])
        files = [k for k, f in self.info["features"].items() if f["dtype"] == "video"]
        aliased = all(k in COMMUNITY_CAMERAS for k in files) and bool(files)
        # camera -> the key its videos are stored under (the same but for the community's LIBERO names)
        self.camera_files = {COMMUNITY_CAMERAS[k] if aliased else k: k for k in files}
        self.cameras = list(self.camera_files)
        self.mirrored = aliased  # frames stored mirrored left to right (the community's LIBERO datasets)
        tasks_path = self.root / "meta/tasks.parquet"
        self.tasks = (read_tasks(tasks_path) if tasks_path.is_file()
                      else {i: t for i, t in enumerate(dict.fromkeys(e["tasks"][0] for e in self.episodes))})
        self._frames_cache: dict[int, pa.Table] = {}

    def __len__(self) -> int:
        return len(self.episodes)

    def _read_parquet(self, path: Path, episode: int | None = None) -> pa.Table:
        return _read_table(path, episode)

    def verify(self, episodes: Sequence[int] | None = None, videos: bool = True) -> None:
        """Check, without decoding, that each episode's data file holds its frames and each video opens
        with its frame count; raise a :class:`DatasetError` naming the first bad file."""
        import av

        for ep in range(len(self)) if episodes is None else episodes:
            if not 0 <= ep < len(self):
                raise DatasetError(f"{self.root} has no episode {ep} (it has {len(self)})")
            e = self.episodes[ep]
            path = self.root / self.info["data_path"].format(chunk_index=e["data/chunk_index"],
                                                             file_index=e["data/file_index"])
            if not path.is_file():
                raise DatasetError(f"missing file {path} (episode {ep})")
            try:
                rows = pq.read_metadata(path).num_rows
            except (pa.ArrowInvalid, OSError) as err:
                raise DatasetError(f"corrupted file {path} (episode {ep}): {_one_line(err)}") from None
            if rows != e["length"]:
                raise DatasetError(f"truncated file {path} (episode {ep}): {rows} frames, expected {e['length']}")
            for cam in self.cameras if videos else ():
                vpath = self.video_path(ep, cam)
                if not vpath.is_file():
                    raise DatasetError(f"video file missing: {vpath} (episode {ep})")
                try:
                    with av.open(str(vpath)) as container:
                        frames = container.streams.video[0].frames if container.streams.video else -1
                except (av.error.FFmpegError, ValueError) as err:
                    raise DatasetError(f"corrupted video file {vpath} (episode {ep}): {_one_line(err)}") from None
                if frames < 0:
                    raise DatasetError(f"corrupted video file {vpath} (episode {ep}): no video stream")
                if frames and frames != e["length"]:
                    raise DatasetError(f"truncated video file {vpath} (episode {ep}): {frames} frames, "
                                       f"expected {e['length']}")

    def video_path(self, episode: int, camera: str) -> Path:
        ep = self.episodes[episode]
        key = self.camera_files.get(camera, camera)
        return self.root / self.info["video_path"].format(
            video_key=key, chunk_index=ep[f"videos/{key}/chunk_index"], file_index=ep[f"videos/{key}/file_index"])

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
        path = self.video_path(episode, camera)
        try:
            frames = read_video(path, expected_frames=ep["length"])
        except HwmError as err:
            raise DatasetError(f"{err} (episode {episode})") from None
        return np.ascontiguousarray(frames[:, :, ::-1]) if self.mirrored else frames

    def column(self, episode: int, key: str) -> np.ndarray | list:
        table = self.frames(episode)
        if key not in table.column_names:
            raise DatasetError(f"episode {episode} has no column {key!r}")
        col = table[key]
        if pa.types.is_fixed_size_list(col.type):
            return np.asarray(col.to_pylist(), dtype=np.float32)
        return col.to_pylist()
