"""The LIBERO backend on the command line and in datasets (needs `make setup-libero`; skipped without the extra):
`hwm sim --backend libero` writes a video, `hwm data generate --backend libero` writes a LeRobot v3 dataset with
the community's LIBERO feature names and shapes, `hwm data annotate` replays it in LIBERO at 100% agreement.

Micro sized: 32 px cameras, a few random steps, one expert step, two 40-step episodes."""

import json

import numpy as np
import pytest

from hwm.cli import main
from hwm.data.lerobot_format import DatasetReader
from hwm.data.video import read_video
from hwm.seeds import TEST
from hwm.sim.libero.suite import libero_available

pytestmark = [pytest.mark.libero,
              pytest.mark.skipif(not libero_available(), reason="needs the LIBERO extra (make setup-libero)")]

SEED = TEST.start
SIZE = 32
STEPS = 40  # control steps per generated episode (--max-steps): enough to replay, short enough for a test


def test_cli_sim_random_actions_write_both_cameras(tmp_path, capsys):
    out = tmp_path / "random.mp4"
    rc = main(["sim", "--backend", "libero", "--task", "libero-loho/t1", "--steps", "5", "--seed", str(SEED),
               "--image-size", str(SIZE), "--video", str(out)])
    assert rc == 0
    assert "after 5 random steps" in capsys.readouterr().out
    video = read_video(out)
    assert video.shape[0] == 5 and video.shape[2] == 2 * SIZE * 2  # two cameras side by side, scaled 2x


def test_the_expert_video_shows_each_step(tmp_path):
    from hwm.sim.demo import record_expert
    from hwm.sim.libero.suite import load_libero_task

    spec = load_libero_task("libero-loho/t1").spec
    lines: list[str] = []
    out = tmp_path / "pick.mp4"
    result = record_expert(spec, SEED, out, plan=spec.reference_actions(spec.problem())[:1], image_size=SIZE,
                           report=lines.append, backend="libero")
    assert result.steps[0].ok and result.libero_success is False
    assert lines[0].startswith("  step 1/1 (pick butter_1 table): ok")
    assert read_video(out).shape[0] == result.n_steps + 10  # every control step, then the last frame held


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("libero") / "ds"
    rc = main(["data", "generate", "--backend", "libero", "--tasks", "libero-loho/t1", "--episodes", "2",
               "--out", str(root), "--workers", "1", "--image-size", str(SIZE), "--max-steps", str(STEPS),
               "--seed-offset", "12345"])
    assert rc == 0
    return root


def test_generate_writes_the_community_libero_features(dataset):
    info = json.loads((dataset / "meta/info.json").read_text())
    assert info["robot_type"] == "libero_panda" and info["fps"] == 20
    f = info["features"]
    assert f["action"]["shape"] == [7] and f["observation.state"]["shape"] == [8]
    assert f["observation.state"]["names"][:3] == ["x", "y", "z"] and len(f["action"]["names"]) == 7
    for key in ("observation.images.image", "observation.images.wrist_image"):
        assert f[key]["dtype"] == "video" and f[key]["shape"] == [SIZE, SIZE, 3]
    assert not any(k.endswith(("agentview", "wrist")) for k in f)
    r = DatasetReader(dataset)
    assert len(r) == 2 and all(e["length"] == STEPS for e in r.episodes)
    meta = r.episodes[1]["hwm"]
    assert meta["backend"] == "libero" and meta["task"] == "libero-loho/t1"
    assert meta["seed"] == r.episodes[0]["hwm"]["seed"] + 1  # the layout seed: what a replay starts from
    assert r.column(0, "action").shape == (STEPS, 7) and r.column(0, "observation.state").shape == (STEPS, 8)
    assert r.cameras == ["observation.images.agentview", "observation.images.wrist"]  # read under the env's names
    assert r.video(0, "observation.images.wrist").shape == (STEPS, SIZE, SIZE, 3)
    assert r.column(0, "logic.state")[0].startswith("(handempty)")
    assert np.abs(r.column(0, "action")).max() <= 1.0


def test_frames_are_stored_as_the_community_datasets_store_them(dataset):
    from hwm.data.generate import GenerateJob, _env

    r = DatasetReader(dataset)
    job = GenerateJob(**json.loads((dataset / "job.json").read_text()))
    env = _env("libero-loho/t1", job, STEPS)  # the env that recorded the dataset (cached in this process)
    obs, _ = env.reset(seed=r.episodes[0]["hwm"]["seed"])
    stored = read_video(r.video_path(0, "observation.images.agentview"))[0].astype(float)  # the file itself
    ours = obs["observation.images.agentview"].astype(float)  # upright: LIBERO's render flipped top to bottom
    mirrored = np.abs(stored - ours[:, ::-1]).mean()  # LIBERO's render turned by 180 degrees
    assert mirrored < 8 and mirrored < 0.5 * np.abs(stored - ours).mean()
    read = r.video(0, "observation.images.agentview")[0].astype(float)  # a reader turns it back to the env's view
    assert np.abs(read - ours).mean() < 8


def test_annotate_replays_in_libero_at_full_agreement_and_inspect_reads_it(dataset, tmp_path, capsys):
    assert main(["data", "annotate", str(dataset)]) == 0
    assert "reproduced on 100.00% of frames" in capsys.readouterr().out
    report = json.loads((dataset / "meta/annotation_report.json").read_text())
    assert report["agreement"] == 1.0 and report["frames"] == 2 * STEPS
    png = tmp_path / "sheet.png"
    assert main(["data", "inspect", str(dataset), "--png", str(png)]) == 0
    text = capsys.readouterr().out
    assert "libero-loho/t1 ×2" in text and "label agreement after replay: 100.00%" in text
    assert png.stat().st_size > 1000


def test_the_benchmark_runs_the_expert_row_in_libero(tmp_path, capsys):
    out = tmp_path / "bench"
    rc = main(["benchmark", "--backend", "libero", "--methods", "expert", "--suite", "libero-loho/t1",
               "--episodes", "1", "--workers", "1", "--videos", "0", "--out", str(out)])
    assert rc == 0
    assert "| expert | **100.0** / **100.0** |" in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert results["methods"]["expert"]["tasks"]["libero-loho/t1"]["success"] == 1.0
    assert json.loads((out / "run.json").read_text())["recorded"]["--backend"] == "libero"
