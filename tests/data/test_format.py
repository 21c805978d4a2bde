import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from hwm.data.dataset import SyncWindowDataset
from hwm.data.lerobot_format import (
    CAMERAS,
    COMMUNITY_CAMERAS,
    DatasetError,
    DatasetReader,
    Episode,
    finalize,
    stage_episode,
    staged_episodes,
)
from hwm.data.normalize import Normalizer
from hwm.errors import HwmError


def _episode(seed: int, n: int = 12) -> Episode:
    rng = np.random.default_rng(seed)
    ep = Episode("short/pick_bowl", "pick up the black bowl", meta={"seed": seed, "success": True})
    for t in range(n):
        sub = 0 if t < n // 2 else 1
        img = np.full((32, 32, 3), 20 * t % 255, dtype=np.uint8)
        ep.add(
            {"observation.state": rng.normal(size=5).astype(np.float32),
             "action": rng.uniform(-1, 1, size=5).astype(np.float32),
             "logic.state": f"(handempty) (t{t})", "logic.action": f"(a{sub})",
             "logic.subtask_index": sub, "logic.keyframe": t in (n // 2 - 1, n - 1),
             "logic.subtask_done": t in (n // 2 - 2, n // 2 - 1, n - 1)},
            {cam: img for cam in CAMERAS},
        )
    return ep


@pytest.fixture
def dataset(tmp_path):
    staging, root = tmp_path / "staging", tmp_path / "ds"
    for i in range(3):
        stage_episode(staging, i, _episode(i, 12 + i), fps=20)
    finalize(root, staging, fps=20)
    return root


def test_layout_and_metadata(dataset):
    info = json.loads((dataset / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 3
    assert info["total_frames"] == 12 + 13 + 14
    assert info["features"]["observation.images.wrist"]["dtype"] == "video"
    assert info["features"]["observation.state"]["shape"] == [5]
    stats = json.loads((dataset / "meta/stats.json").read_text())
    assert set(stats["action"]) >= {"mean", "std", "min", "max", "q01", "q99"}
    assert (dataset / "data/chunk-000/file-002.parquet").is_file()
    assert (dataset / "videos/observation.images.agentview/chunk-000/file-001.mp4").is_file()
    frames = pq.read_table(dataset / "data/chunk-000/file-001.parquet").to_pydict()
    assert frames["index"][0] == 12 and frames["episode_index"][0] == 1
    tasks = pq.read_table(dataset / "meta/tasks.parquet").to_pydict()
    assert tasks["__index_level_0__"] == ["pick up the black bowl"] and tasks["task_index"] == [0]


def test_reader_round_trip(dataset):
    r = DatasetReader(dataset)
    assert len(r) == 3 and r.episodes[2]["hwm"]["seed"] == 2
    assert r.column(1, "logic.state")[3] == "(handempty) (t3)"
    video = r.video(0, CAMERAS[0])
    assert video.shape == (12, 32, 32, 3)
    assert abs(int(video[5, 0, 0, 0]) - 100) <= 3  # lossy but close


def test_the_community_libero_cameras_read_under_the_env_names_and_view(tmp_path):
    """A dataset with the community's LIBERO camera keys (its frames mirrored left to right) reads as the env's."""
    staging, root = tmp_path / "staging", tmp_path / "ds"
    ep = Episode("libero-loho/t1", "put it away", meta={"seed": 0})
    img = np.zeros((32, 32, 3), dtype=np.uint8)
    img[:, 16:] = 200  # the env's view: bright on the right; stored mirrored, bright on the left
    for _ in range(6):
        ep.add({"observation.state": np.zeros(8, np.float32), "action": np.zeros(7, np.float32)},
               {key: img[:, ::-1] for key in COMMUNITY_CAMERAS})
    stage_episode(staging, 0, ep, fps=20)
    finalize(root, staging, fps=20)
    r = DatasetReader(root)
    assert sorted(r.cameras) == sorted(CAMERAS) and r.mirrored
    frame = r.video(0, "observation.images.agentview")[0].astype(int)
    assert frame[:, 20:].mean() > 150 > 50 > frame[:, :12].mean()  # turned back to the env's view
    assert r.video_path(0, "observation.images.wrist").parts[-3] == "observation.images.wrist_image"
    r.verify()
    assert not DatasetReader(_built_in(tmp_path)).mirrored  # our own names are read as they are


def _built_in(tmp_path):
    staging, root = tmp_path / "s2", tmp_path / "d2"
    stage_episode(staging, 0, _episode(0), fps=20)
    finalize(root, staging, fps=20)
    return root


def test_windows_chunks_padding_and_goal_keyframe(dataset):
    ds = SyncWindowDataset(dataset, chunk_size=4)
    assert len(ds) == 39
    item = ds[10]  # episode 0, frame 10 of 12: the last two actions are padding
    assert item["action"].shape == (4, 5)
    assert item["action_is_pad"].tolist() == [False, False, True, True]
    assert item["observation.images.agentview"].shape == (3, 32, 32)
    # frame 2 is in subtask 0, whose keyframe is frame 5 (pixel value 100)
    goal = ds[2]["goal.images.agentview"]
    assert abs(float(goal[0, 0, 0]) * 255 - 100) <= 3
    raw = DatasetReader(dataset).column(0, "action")[10]
    back = ds.normalizer.unnormalize("action", item["action"][0].numpy())
    np.testing.assert_allclose(back, raw, atol=1e-5)


def test_resume_skips_finished_and_ignores_half_written(tmp_path):
    staging = tmp_path / "staging"
    stage_episode(staging, 0, _episode(0), fps=20)
    half = staging / "episode_000001"
    half.mkdir()
    (half / "frames.parquet").write_bytes(b"partial")  # killed before the done marker
    assert staged_episodes(staging) == [0]
    with pytest.raises(DatasetError, match=r"episodes \[1\] are not finished"):
        stage_episode(staging, 2, _episode(2), fps=20) or finalize(tmp_path / "ds", staging, fps=20)
    stage_episode(staging, 1, _episode(1), fps=20)  # the resumed run redoes episode 1 cleanly
    assert finalize(tmp_path / "ds", staging, fps=20)["total_episodes"] == 3


def test_corrupted_and_truncated_files_name_file_and_episode(dataset):
    (dataset / "data/chunk-000/file-001.parquet").write_bytes(b"garbage")
    r = DatasetReader(dataset)
    with pytest.raises(DatasetError, match=r"file-001.parquet \(episode 1\)"):
        r.frames(1)
    video = dataset / "videos/observation.images.wrist/chunk-000/file-002.mp4"
    video.write_bytes(video.read_bytes()[:200])
    with pytest.raises(DatasetError, match=r"file-002.mp4.*\(episode 2\)"):
        r.video(2, "observation.images.wrist")
    with pytest.raises(DatasetError, match="not an hwm dataset"):
        DatasetReader(dataset / "nope")


def test_normalizer_modes_and_missing_stats():
    stats = {"action": {"mean": [0.0], "std": [2.0], "q01": [-1.0], "q99": [3.0]}}
    n = Normalizer(stats, {"action": "quantile"})
    np.testing.assert_allclose(n.normalize("action", np.array([3.0])), [1.0])
    np.testing.assert_allclose(n.normalize("action", np.array([-1.0])), [-1.0])
    assert Normalizer(stats, {"action": "mean_std"}).normalize("action", np.array([4.0]))[0] == 2.0
    assert n.fingerprint() != Normalizer(stats, {"action": "mean_std"}).fingerprint()
    with pytest.raises(HwmError, match="no normalization statistics for 'observation.state'"):
        Normalizer(stats, {"observation.state": "mean_std"})
