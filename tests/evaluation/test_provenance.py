"""Benchmark folders: run.json provenance (a resume with other options is refused, --force-new starts afresh),
unreadable episode files are redone, and results are written atomically (hwm/fileio.py, hwm/provenance.py)."""

import json
import logging

import pytest

import hwm.evaluation.harness as harness
from hwm.errors import HwmError
from hwm.evaluation.harness import BenchmarkConfig, aggregate, episode_path, run_benchmark
from hwm.fileio import atomic_path, atomic_write_json, atomic_write_text
from hwm.provenance import RUN_FILE, checkpoint_hashes

TASK = "short/alphabet_soup_in_basket"


@pytest.fixture
def ran(monkeypatch):
    """Episodes run without the simulator: each writes a result that records the options it ran with."""
    seeds: list[int] = []

    def fake(job):
        seeds.append(job.seed)
        data = {"success": True, "q_score": 1.0, "state_exact": True, "plan_ok": True, "seconds": 0.1,
                "control_steps": 10, "options": dict(job.options)}
        job.path.parent.mkdir(parents=True, exist_ok=True)
        job.path.write_text(json.dumps(data))
        return data

    monkeypatch.setattr(harness, "run_job", fake)
    return seeds


def _cfg(**options) -> BenchmarkConfig:
    return BenchmarkConfig(["expert"], [TASK], episodes=2, workers=1, videos=0, checkpoints="no-such-folder",
                           options=options)


def test_a_resume_with_other_set_options_is_refused_in_one_line_naming_the_difference(tmp_path, ran):
    run_benchmark(_cfg(subtask_steps=5), tmp_path)
    record = json.loads((tmp_path / RUN_FILE).read_text())
    assert record["options"] == {"--set subtask_steps": 5} and record["code"]["hwm"]
    assert record["recorded"]["--workers"] == 1  # recorded, not compared
    with pytest.raises(HwmError) as err:
        run_benchmark(_cfg(), tmp_path)
    text = str(err.value)
    assert f"--set subtask_steps: 5 in {tmp_path / RUN_FILE}, not given now" in text and "\n" not in text
    assert "--force-new" in text
    with pytest.raises(HwmError, match="--set subtask_steps: 5 in .*, 400 now"):
        run_benchmark(_cfg(subtask_steps=400), tmp_path)
    assert ran == [2_000_000, 2_000_001]  # nothing ran under the other options
    # Options that do not change results are no difference: workers, videos, more episodes or methods.
    more = BenchmarkConfig(["expert", "hwm"], [TASK], episodes=3, workers=4, videos=1,
                           checkpoints="no-such-folder", options={"subtask_steps": 5})
    harness.start_benchmark_run(more, tmp_path)
    assert json.loads((tmp_path / RUN_FILE).read_text())["recorded"]["--workers"] == 4
    run_benchmark(_cfg(subtask_steps=5), tmp_path)
    assert ran == [2_000_000, 2_000_001]  # resumed: both were done


def test_force_new_moves_the_old_episodes_aside_and_starts_afresh(tmp_path, ran):
    run_benchmark(_cfg(subtask_steps=5), tmp_path)
    results = run_benchmark(_cfg(), tmp_path, force_new=True)
    assert ran == [2_000_000, 2_000_001] * 2  # every episode again
    assert results["methods"]["expert"]["tasks"][TASK]["episodes"] == 2
    (old,) = tmp_path.glob("replaced-*")
    assert json.loads((old / RUN_FILE).read_text())["options"] == {"--set subtask_steps": 5}
    assert len(list((old / "episodes").rglob("*.json"))) == 2 and (old / "results.json").is_file()
    new = json.loads(episode_path(tmp_path, "expert", TASK, 2_000_000).read_text())
    assert new["options"] == {}
    assert json.loads((tmp_path / RUN_FILE).read_text())["options"] == {}


def test_the_benchmark_cli_takes_force_new(tmp_path, ran):
    import argparse

    from hwm.cli.benchmark import add_benchmark_arguments, run_benchmark_cli

    p = argparse.ArgumentParser()
    add_benchmark_arguments(p)
    common = ["--methods", "expert", "--suite", TASK, "--episodes", "1", "--workers", "1", "--videos", "0",
              "--out", str(tmp_path)]
    assert run_benchmark_cli(p.parse_args([*common, "--set", "retry_after=200"])) == 0
    with pytest.raises(HwmError, match="--set retry_after: 200 in"):
        run_benchmark_cli(p.parse_args(common))
    assert run_benchmark_cli(p.parse_args([*common, "--force-new"])) == 0
    assert len(ran) == 2


def test_changed_checkpoint_files_are_a_difference(tmp_path, ran):
    ckpt = tmp_path / "ckpt"
    (ckpt / "vla").mkdir(parents=True)
    (ckpt / "vla/model.safetensors").write_bytes(b"weights")
    out = tmp_path / "out"
    cfg = BenchmarkConfig(["expert"], [TASK], episodes=1, workers=1, videos=0, checkpoints=str(ckpt))
    run_benchmark(cfg, out)
    (ckpt / "vla/model.safetensors").write_bytes(b"retrained")
    with pytest.raises(HwmError, match=r"--checkpoints vla/model.safetensors: sha256 \w+ in .*run.json, "
                                       r"sha256 \w+ now"):
        run_benchmark(cfg, out)
    # With a manifest, its sha256 per file are the hashes (the loaders check them against the files).
    (ckpt / "manifest.json").write_text(json.dumps({"components": {"vla": {"files": {
        "model.safetensors": {"sha256": "ab" * 32, "bytes": 9}}}}}))
    assert checkpoint_hashes(ckpt) == {"vla/model.safetensors": "ab" * 32}


def test_a_truncated_episode_file_is_run_again_with_a_warning(tmp_path, ran, caplog):
    run_benchmark(_cfg(), tmp_path)
    path = episode_path(tmp_path, "expert", TASK, 2_000_001)
    path.write_text(path.read_text()[:20])  # cut short
    with caplog.at_level(logging.WARNING):
        aggregate(tmp_path, ["expert"], [TASK], 2, 2_000_000)  # --report-only: the table leaves it out
    assert "unreadable episode file" in caplog.text
    assert json.loads((tmp_path / "results.json").read_text())["methods"]["expert"]["tasks"][TASK]["episodes"] == 1
    ran.clear()
    results = run_benchmark(_cfg(), tmp_path)
    assert ran == [2_000_001] and results["methods"]["expert"]["tasks"][TASK]["episodes"] == 2


def test_a_malformed_run_record_is_one_line(tmp_path, ran):
    (tmp_path / RUN_FILE).write_text('{"options": ')
    with pytest.raises(HwmError, match=r"run.json: malformed JSON .*--force-new starts afresh"):
        run_benchmark(_cfg(), tmp_path)
    run_benchmark(_cfg(), tmp_path, force_new=True)


def test_an_atomic_write_leaves_the_old_file_and_no_partial_one_when_the_writer_raises(tmp_path):
    target = tmp_path / "results.json"
    atomic_write_text(target, "old")

    class Boom(Exception):
        pass

    with pytest.raises(Boom), atomic_path(target) as tmp:
        tmp.write_text("half of the new")
        raise Boom
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]
    with atomic_path(tmp_path / "chart.png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path  # writers that pick the format see it
        tmp.write_bytes(b"png")
    assert (tmp_path / "chart.png").read_bytes() == b"png"
    with pytest.raises(TypeError):
        atomic_write_json(tmp_path / "new.json", {"x": object()})  # not serializable: fails before any file
    assert not (tmp_path / "new.json").exists() and len(list(tmp_path.iterdir())) == 2
