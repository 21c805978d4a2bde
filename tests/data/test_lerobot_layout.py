"""The dataset read by LeRobot v3's rules (without LeRobot), the upgrade of older datasets, bad input."""

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from test_format import _episode

from hwm.cli import main
from hwm.data.generate import GenerateJob, generate
from hwm.data.lerobot_format import (
    CAMERAS,
    DatasetError,
    DatasetReader,
    finalize,
    read_tasks,
    sample_frame_indices,
    stage_episode,
)
from hwm.data.normalize import compute_stats
from hwm.data.upgrade import check_layout, upgrade

LEROBOT_DEFAULTS = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64", "index": "int64",
                    "task_index": "int64"}
VIDEO_INFO = {"video.height", "video.width", "video.codec", "video.pix_fmt", "video.is_depth_map", "video.fps",
              "video.channels", "has_audio"}
STATS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "ds"
    generate(GenerateJob(out=str(out), tasks=["short/open_drawer", "short/butter_in_basket"], episodes=2,
                         seed_start=9_000_000, image_size=32, imperfect=0.0), workers=1)
    return out


@pytest.fixture
def synthetic(tmp_path):
    staging, root = tmp_path / "staging", tmp_path / "ds"
    for i in range(3):
        stage_episode(staging, i, _episode(i, 12 + i), fps=20)
    finalize(root, staging, fps=20)
    return root


def test_generated_dataset_reads_by_lerobot_rules(generated):
    root = generated
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["data_files_size_in_mb"] == 100 and info["video_files_size_in_mb"] == 200
    assert info["splits"] == {"train": "0:2"} and info["total_tasks"] == 2
    feats = info["features"]
    assert all(isinstance(f["shape"], list) and f["shape"] for f in feats.values())  # tuple(ft["shape"]) works
    for key, dtype in LEROBOT_DEFAULTS.items():
        assert feats[key] == {"dtype": dtype, "shape": [1], "names": None}
    for cam in CAMERAS:
        f = feats[cam]
        assert f["dtype"] == "video" and f["shape"] == [32, 32, 3] and f["names"] == ["height", "width", "channels"]
        assert set(f["info"]) == VIDEO_INFO
        assert f["info"]["video.codec"] == "h264" and f["info"]["video.pix_fmt"] == "yuv420p"
        assert f["info"]["video.fps"] == info["fps"] and f["info"]["has_audio"] is False
    assert feats["logic.target_position"] == {"dtype": "float32", "shape": [3], "names": None}

    # Every non-video feature is a data column whose type is what LeRobot's features map it to.
    table = pq.read_table(root / "data/chunk-000/file-001.parquet")
    for name, f in feats.items():
        if f["dtype"] == "video":
            continue
        t = table.schema.field(name).type
        if f["shape"] == [1]:
            assert t == (pa.string() if f["dtype"] == "string" else pa.from_numpy_dtype(np.dtype(f["dtype"]))), name
        else:
            assert pa.types.is_fixed_size_list(t) and t.list_size == f["shape"][0], name

    # The tasks table: the text is the pandas index, as `pd.read_parquet` restores it.
    tasks = pq.read_table(root / "meta/tasks.parquet")
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["__index_level_0__"]
    assert tasks.column_names == ["task_index", "__index_level_0__"]
    r = DatasetReader(root)
    for ep in r.episodes:  # ds[i]["task"] = tasks.iloc[task_index].name
        task_index = r.column(ep["episode_index"], "task_index")[0]
        assert tasks["__index_level_0__"][task_index].as_py() == ep["tasks"][0]
        assert tasks["task_index"][task_index].as_py() == task_index

    # Statistics: every numeric and image feature, with the shapes LeRobot checks.
    stats = json.loads((root / "meta/stats.json").read_text())
    numeric = {n for n, f in feats.items() if f["dtype"] != "string"}
    assert set(stats) == numeric
    for name in numeric:
        assert set(stats[name]) == STATS, name
        assert stats[name]["count"] == [r.info["total_frames"]] or feats[name]["dtype"] == "video"
        want = (3, 1, 1) if feats[name]["dtype"] == "video" else tuple(feats[name]["shape"])
        for k, v in stats[name].items():
            assert np.asarray(v).shape == ((1,) if k == "count" else want), (name, k)
    for cam in CAMERAS:
        s = {k: np.asarray(v).reshape(-1) for k, v in stats[cam].items()}
        assert np.all((s["min"] >= 0) & (s["max"] <= 1))
        assert np.all(s["min"] <= s["q50"]) and np.all(s["q50"] <= s["max"])
        frames = np.concatenate([r.video(e, cam)[sample_frame_indices(r.episodes[e]["length"])] for e in range(2)])
        np.testing.assert_allclose(s["mean"], frames.reshape(-1, 3).mean(0) / 255, atol=1e-9)
        np.testing.assert_allclose(s["std"], frames.reshape(-1, 3).std(0) / 255, atol=1e-9)
        np.testing.assert_allclose(s["q01"], np.quantile(frames.reshape(-1, 3), 0.01, axis=0) / 255, atol=1e-9)
        assert s["count"][0] == len(frames)
    # The normalization statistics are unchanged (exact over all frames).
    action = np.concatenate([r.column(e, "action") for e in range(2)])
    old = compute_stats(action)
    for k in ("mean", "std", "min", "max", "q01", "q99"):
        np.testing.assert_allclose(stats["action"][k], old[k], rtol=1e-12)

    # The episodes table: LeRobot's columns, per-episode statistics included.
    eps = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    names = set(eps.column_names)
    assert {"episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
            "dataset_to_index", "meta/episodes/chunk_index", "meta/episodes/file_index"} <= names
    for cam in CAMERAS:
        assert {f"videos/{cam}/{k}" for k in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")} <= names
    assert {f"stats/{n}/{k}" for n in numeric for k in STATS} <= names
    row = eps.to_pylist()[1]
    assert row["stats/action/count"] == [row["length"]]
    assert np.asarray(row["stats/observation.images.wrist/mean"]).shape == (3, 1, 1)
    assert row["dataset_to_index"] - row["dataset_from_index"] == row["length"]
    assert check_layout(root) == []
    assert r.tasks == {i: e["tasks"][0] for i, e in enumerate(r.episodes)}  # two episodes, two tasks


def _old_layout(root):
    """Turn a dataset into what `finalize` wrote before hwm 0.2."""
    info = json.loads((root / "meta/info.json").read_text())
    base = ("index", "episode_index", "frame_index", "timestamp", "task_index")
    feats = {k: info["features"][k] for k in base}
    feats |= {k: f for k, f in info["features"].items() if k not in base and f["dtype"] != "video"}
    for k, f in info["features"].items():
        if f["dtype"] == "video":
            feats[k] = {"dtype": "video", "shape": None, "names": ["height", "width", "channels"],
                        "info": {"video.fps": info["fps"], "video.codec": "h264", "video.pix_fmt": "yuv420p"}}
    old = {k: info[k] for k in ("codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
                                "chunks_size", "fps", "splits", "data_path", "video_path")}
    (root / "meta/info.json").write_text(json.dumps({**old, "features": feats}, indent=1))
    tasks = read_tasks(root / "meta/tasks.parquet")
    pq.write_table(pa.table({"task_index": list(tasks), "task": list(tasks.values())}), root / "meta/tasks.parquet")
    r = DatasetReader(root)
    stats = {k: compute_stats(np.concatenate([r.column(e, k) for e in range(len(r))]))
             for k in ("observation.state", "action")}
    (root / "meta/stats.json").write_text(json.dumps(stats, indent=1))
    path = root / "meta/episodes/chunk-000/file-000.parquet"
    eps = pq.read_table(path)
    pq.write_table(eps.select([c for c in eps.column_names if not c.startswith(("stats/", "meta/"))]), path)


META = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet")


def _meta(root) -> dict:
    out = {}
    for name in META:
        if name.endswith(".json"):
            out[name] = json.loads((root / name).read_text())
        else:
            t = pq.read_table(root / name)
            out[name] = (t.to_pylist(), t.schema.metadata)
    return out


def test_old_dataset_upgrades_to_what_finalize_writes(synthetic, tmp_path):
    fresh = _meta(synthetic)
    old = tmp_path / "old"
    shutil.copytree(synthetic, old)
    _old_layout(old)
    deviations = check_layout(old)
    text = "\n".join(deviations)
    assert "shape None, not a list" in text and "lacks info video.height" in text
    assert "data_files_size_in_mb" in text and "not the table's index" in text
    assert "no statistics for" in text and "logic.subtask_index" in text
    r = DatasetReader(old)  # older datasets still read
    assert r.tasks == {0: "pick up the black bowl"} and r.cameras == list(CAMERAS)
    assert inspect_lines(old, tmp_path).count("deviates from the LeRobot v3 layout") == 1
    before, info = upgrade(old)
    assert before == deviations and info["total_frames"] == 39
    assert _meta(old) == fresh
    assert check_layout(old) == []
    snapshot = {n: (old / n).read_bytes() for n in META}
    assert upgrade(old)[0] == []  # idempotent
    assert {n: (old / n).read_bytes() for n in META} == snapshot
    assert main(["data", "upgrade", str(old), "--check"]) == 0


def inspect_lines(root, tmp_path) -> str:
    from hwm.data.inspect import inspect_dataset

    return inspect_dataset(root, 0, tmp_path / "sheet.png")


def test_tasks_table_layouts(tmp_path):
    path = tmp_path / "tasks.parquet"
    pq.write_table(pa.table({"task_index": [0, 1], "task": ["a", "b"]}), path)  # ours before 0.2
    assert read_tasks(path) == {0: "a", 1: "b"}
    pq.write_table(pa.table({"task_index": [1, 0], "__index_level_0__": ["b", "a"]}), path)  # pandas, no metadata
    assert read_tasks(path) == {0: "a", 1: "b"}
    named = pa.table({"task_index": [0, 1], "instruction": ["a", "b"]}).replace_schema_metadata(
        {b"pandas": json.dumps({"index_columns": ["instruction"]}).encode()})  # a named pandas index
    pq.write_table(named, path)
    assert read_tasks(path) == {0: "a", 1: "b"}
    pq.write_table(pa.table({"task_index": [0], "what": ["a"]}), path)
    with pytest.raises(DatasetError, match="no task text"):
        read_tasks(path)


def _files(root) -> dict:
    return {p: p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _break_info_missing(root):
    (root / "meta/info.json").unlink()
    return "meta/info.json is missing"


def _break_info_malformed(root):
    (root / "meta/info.json").write_text('{"fps": 20, "features": ')
    return "info.json: malformed JSON"


def _break_info_keys(root):
    info = json.loads((root / "meta/info.json").read_text())
    del info["features"]
    (root / "meta/info.json").write_text(json.dumps(info))
    return r"info.json: missing key\(s\) \['features'\]"


def _break_parquet(root):
    path = root / "data/chunk-000/file-001.parquet"
    path.write_bytes(path.read_bytes()[:300])
    return r"corrupted file .*file-001.parquet \(episode 1\)"


def _break_parquet_rows(root):
    path = root / "data/chunk-000/file-002.parquet"
    pq.write_table(pq.read_table(path).slice(0, 5), path)
    return r"truncated file .*file-002.parquet \(episode 2\): 5 frames, expected 14"


def _break_video(root):
    path = root / "videos/observation.images.wrist/chunk-000/file-002.mp4"
    path.write_bytes(path.read_bytes()[:200])
    return r"video file .*wrist/chunk-000/file-002.mp4.*\(episode 2\)"


def _break_stats_shape(root):
    stats = json.loads((root / "meta/stats.json").read_text())
    stats["action"]["mean"] = stats["action"]["mean"][:3]
    (root / "meta/stats.json").write_text(json.dumps(stats))
    return r"stats.json does not match the features .*'action' 'mean' has shape \[3\], the feature needs \[5\]"


def _break_stats_feature(root):
    stats = json.loads((root / "meta/stats.json").read_text())
    stats["observation.velocity"] = stats["action"]
    (root / "meta/stats.json").write_text(json.dumps(stats))
    return r"stats.json does not match .*'observation.velocity', which is not a feature"


BREAKS = [_break_info_missing, _break_info_malformed, _break_info_keys, _break_parquet, _break_parquet_rows,
          _break_video, _break_stats_shape, _break_stats_feature]


def _applies(breaks, command: str) -> bool:
    """Annotation replays actions and never reads the videos; upgrade recomputes the statistics."""
    return not ((command == "annotate" and breaks is _break_video)
                or (command == "upgrade" and breaks.__name__.startswith("_break_stats")))


@pytest.mark.parametrize(("breaks", "command"),
                         [(b, c) for c in ("inspect", "annotate", "upgrade") for b in BREAKS if _applies(b, c)],
                         ids=lambda x: x if isinstance(x, str) else x.__name__.removeprefix("_break_"))
def test_bad_input_is_one_line_and_writes_nothing(synthetic, breaks, command, capsys):
    import re

    want = breaks(synthetic)
    before = _files(synthetic)
    capsys.readouterr()
    assert main(["data", command, str(synthetic)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(want, err), err
    assert _files(synthetic) == before  # nothing written over, nothing added


def test_upgrade_recomputes_stats_that_do_not_match(synthetic):
    fresh = _meta(synthetic)
    _break_stats_shape(synthetic)
    assert main(["data", "upgrade", str(synthetic)]) == 0
    assert _meta(synthetic) == fresh
