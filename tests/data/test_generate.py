import json

import pyarrow.parquet as pq
import pytest

from hwm.data.dataset import SyncWindowDataset
from hwm.data.generate import GenerateJob, annotate, generate
from hwm.data.inspect import inspect_dataset
from hwm.data.lerobot_format import DatasetError, DatasetReader
from hwm.errors import HwmError


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "ds"
    job = GenerateJob(out=str(out), tasks=["short/butter_in_basket", "short/open_drawer"], episodes=2,
                      seed_start=9_000_000, image_size=32, imperfect=0.0)
    generate(job, workers=1)
    return out, job


def test_generated_dataset_is_synchronized(dataset):
    root, _ = dataset
    r = DatasetReader(root)
    assert len(r) == 2 and all(e["hwm"]["success"] for e in r.episodes)
    states = r.column(0, "logic.state")
    actions = r.column(0, "logic.action")
    assert states[0].startswith("(handempty)") and "(in butter_1 basket_1)" in states[-1]
    assert actions[0] == "(pick butter_1 table)" and actions[-1] == "(put-in butter_1 basket_1)"
    keys = [t for t, k in enumerate(r.column(0, "logic.keyframe")) if k]
    assert len(keys) == 2 and keys[-1] == len(states) - 1
    assert "(grasped butter_1)" in states[keys[0]]  # the pick's keyframe shows the butter held
    done = r.column(0, "logic.subtask_done")
    assert done[keys[0]] and not done[0]
    assert r.video(1, "observation.images.wrist").shape[1:] == (32, 32, 3)
    item = SyncWindowDataset(root, chunk_size=5)[3]
    assert item["action"].shape == (5, 5) and item["goal.images.agentview"].shape == (3, 32, 32)


def test_generation_resumes_and_refuses_other_settings(dataset):
    _, job = dataset
    info = generate(job, workers=1)  # nothing left to do
    assert info["generation"]["episodes_this_run"] == 0 and info["total_episodes"] == 2
    with pytest.raises(HwmError, match="other settings"):
        generate(GenerateJob(**{**job.__dict__, "episodes": 3}), workers=1)


def test_settings_added_later_read_as_defaults_and_bad_ones_fail(dataset):
    root, job = dataset
    saved = json.loads((root / "job.json").read_text())
    (root / "job.json").write_text(json.dumps({k: v for k, v in saved.items()
                                               if k not in ("plan_order", "place_spot")}))
    try:  # a folder from before plan_order / place_spot existed resumes with the defaults
        assert generate(job, workers=1)["generation"]["episodes_this_run"] == 0
    finally:
        (root / "job.json").write_text(json.dumps(saved))
    with pytest.raises(HwmError, match="plan_order"):
        GenerateJob(out=str(root), tasks=job.tasks, episodes=1, seed_start=0, plan_order="shuffled")
    with pytest.raises(HwmError, match="place_spot"):
        GenerateJob(out=str(root), tasks=job.tasks, episodes=1, seed_start=0, place_spot="anywhere")


def test_random_plan_order_records_the_drawn_plan(tmp_path):
    import random

    from hwm.data.generate import record_episode
    from hwm.logic.codec import format_plan
    from hwm.logic.planner import random_optimal_plan
    from hwm.tasks import load_task

    job = GenerateJob(out=str(tmp_path / "ds"), tasks=["loho/t1"], episodes=1, seed_start=9_000_100,
                      image_size=16, cameras=["agentview"], imperfect=0.0, plan_order="random")
    episode = record_episode(job, 0)
    drawn = random_optimal_plan(load_task("loho/t1").problem(), random.Random("plan-order 9000100"))
    assert episode.meta["success"] and episode.meta["plan"] == format_plan(drawn)
    steps = list(dict.fromkeys(episode.frames["logic.action"]))  # the subtasks in the order they ran
    assert steps == [str(a) for a in drawn]


def test_random_goal_episodes_demonstrate_another_goal_in_the_same_scene(tmp_path):
    import random

    from hwm.data.generate import record_episode
    from hwm.logic.codec import format_plan, format_state
    from hwm.tasks import load_task
    from hwm.tasks.scene_goals import random_scene_goal

    job = GenerateJob(out=str(tmp_path / "ds"), tasks=["loho/t3"], episodes=1, seed_start=9_000_200,
                      image_size=16, cameras=["agentview"], imperfect=0.0, plan_order="random-goal")
    episode = record_episode(job, 0)
    spec = random_scene_goal(load_task("loho/t3"), random.Random("goal 9000200"))
    assert episode.meta["task"] == "loho/t3" and episode.meta["goal"] == format_state(spec.goal)
    assert episode.meta["plan"] == format_plan(spec.reference_actions(spec.problem()))
    assert episode.meta["success"] and episode.instruction == spec.instruction
    assert spec.goal != load_task("loho/t3").goal
    with pytest.raises(HwmError, match="random-goal needs the built-in simulator"):
        GenerateJob(out=str(tmp_path / "x"), tasks=["libero-loho/t1"], episodes=1, seed_start=0,
                    plan_order="random-goal", backend="libero", imperfect=0.0)


def test_replay_annotation_reproduces_labels_and_fills_missing_ones(dataset, tmp_path):
    root, _ = dataset
    report = annotate(root)
    assert report["agreement"] >= 0.995
    assert "label agreement after replay" in inspect_dataset(root, 0, tmp_path / "sheet.png")
    assert (tmp_path / "sheet.png").stat().st_size > 1000
    # A dataset that carries only states, actions and images: annotation writes the labels.
    import shutil

    bare = tmp_path / "bare"
    shutil.copytree(root, bare)
    path = bare / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    pq.write_table(table.drop_columns(["logic.state", "logic.action"]), path)
    annotate(bare, [0])
    states = DatasetReader(bare).column(0, "logic.state")
    assert states == DatasetReader(root).column(0, "logic.state")


def test_truncated_episode_names_file_and_episode(dataset, tmp_path):
    root, _ = dataset
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(root, broken)
    path = broken / "data/chunk-000/file-001.parquet"
    table = pq.read_table(path)
    pq.write_table(table.slice(0, 10), path)
    with pytest.raises(DatasetError, match=r"truncated file .*file-001.parquet \(episode 1\)"):
        DatasetReader(broken).frames(1)
    info = json.loads((broken / "meta/info.json").read_text())
    assert info["total_episodes"] == 2
