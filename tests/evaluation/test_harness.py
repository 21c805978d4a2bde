import json

import pytest

import hwm.evaluation.harness as harness
from hwm.errors import HwmError
from hwm.evaluation.harness import BenchmarkConfig, episode_path, run_benchmark
from hwm.evaluation.report import write_table

TASK = "short/alphabet_soup_in_basket"


def _subtask(action: str, fired: bool, ok: bool) -> str:
    """One subtask line of a runtime trace."""
    return json.dumps({"event": "subtask", "text": action, "action": action, "fired": fired, "steps": 9,
                       "effect_holds": ok})


def test_an_interrupted_benchmark_resumes_and_writes_table_chart_and_results(tmp_path, monkeypatch):
    cfg = BenchmarkConfig(["expert"], [TASK], episodes=3, workers=1, videos=0)
    ran = []
    real = harness.run_job

    def counting(job):
        ran.append(job.seed)
        if len(ran) == 2 and not (tmp_path / "interrupted").exists():
            (tmp_path / "interrupted").touch()
            raise KeyboardInterrupt  # the run dies midway
        return real(job)

    monkeypatch.setattr(harness, "run_job", counting)
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(cfg, tmp_path)
    assert len(list((tmp_path / "episodes").rglob("*.json"))) == 1
    ran.clear()
    results = run_benchmark(cfg, tmp_path)
    assert len(ran) == 2  # only the two missing episodes ran again
    row = results["methods"]["expert"]
    assert row["tasks"][TASK]["episodes"] == 3 and row["success"] == 1.0
    assert json.loads((tmp_path / "results.json").read_text())["methods"]["expert"]["q_score"] == 1.0
    assert "| expert |" in (tmp_path / "table.md").read_text()
    assert "| expert | pick table | 3 | 100% |" in (tmp_path / "subtasks.md").read_text()
    assert (tmp_path / "chart.png").stat().st_size > 1000
    # The same seeds give the same episode again.
    first = json.loads(episode_path(tmp_path, "expert", TASK, cfg.first_seed).read_text())
    again = real(harness.EpisodeJob("expert", TASK, cfg.first_seed, str(tmp_path / "b"), "checkpoints/tiny",
                                    trace=False))
    assert again["control_steps"] == first["control_steps"] and again["success"] == first["success"]


def test_a_method_that_reads_no_camera_runs_without_rendering_and_the_same(tmp_path, monkeypatch):
    import hwm.sim.backends as backends
    from hwm.runtime.controller import reads_images
    from hwm.runtime.methods import build_method

    assert not reads_images(build_method("expert"))
    made = []
    real_make = backends.BuiltinBackend.make_env

    def make_env(self, task, **kw):
        made.append(kw.get("cameras"))
        return real_make(self, task, **kw)

    monkeypatch.setattr(backends.BuiltinBackend, "make_env", make_env)
    monkeypatch.setattr(harness, "_CACHE", {})  # envs made by earlier tests would hide the calls
    plain = harness.run_job(harness.EpisodeJob("expert", TASK, 2000000, str(tmp_path / "a"), "checkpoints/tiny",
                                               trace=False))
    filmed = harness.run_job(harness.EpisodeJob("expert", TASK, 2000000, str(tmp_path / "b"), "checkpoints/tiny",
                                                trace=False, video=True))
    assert made == [(), ("agentview", "wrist")]  # a camera only for the episode with a video
    assert plain["control_steps"] == filmed["control_steps"] and plain["success"] and filmed["success"]
    assert episode_path(tmp_path / "b", "expert", TASK, 2000000).with_suffix(".mp4").stat().st_size > 1000


def test_report_only_tabulates_the_episodes_so_far_without_running(tmp_path, monkeypatch, capsys):
    import argparse

    from hwm.cli.benchmark import add_benchmark_arguments, run_benchmark_cli

    p = argparse.ArgumentParser()
    add_benchmark_arguments(p)
    args = p.parse_args(["--methods", "expert", "--suite", TASK, "--episodes", "4", "--out", str(tmp_path),
                         "--report-only"])
    with pytest.raises(HwmError, match="no finished episodes"):
        run_benchmark_cli(args)
    run_benchmark(BenchmarkConfig(["expert"], [TASK], episodes=1, workers=1, videos=0), tmp_path)
    monkeypatch.setattr(harness, "run_job", lambda job: pytest.fail("--report-only ran an episode"))
    assert run_benchmark_cli(args) == 0
    assert "1 episodes per cell" in capsys.readouterr().out  # the caption says how many there are
    assert json.loads((tmp_path / "results.json").read_text())["methods"]["expert"]["tasks"][TASK]["episodes"] == 1


def test_seeds_outside_the_eval_range_are_refused(tmp_path):
    with pytest.raises(HwmError, match=r"eval seeds must lie in \[2000000"):
        BenchmarkConfig(["expert"], [TASK], episodes=2, first_seed=5).jobs(tmp_path)
    # validation layouts (for choosing runtime options) are their own range
    valid = BenchmarkConfig(["expert"], [TASK], episodes=2, first_seed=1_000_000, split="valid").jobs(tmp_path)
    assert [j.seed for j in valid] == [1_000_000, 1_000_001]
    with pytest.raises(HwmError, match="valid seeds"):
        BenchmarkConfig(["expert"], [TASK], episodes=2, first_seed=2_000_000, split="valid").jobs(tmp_path)
    with pytest.raises(HwmError, match="split"):
        BenchmarkConfig(["expert"], [TASK], episodes=2, split="train").jobs(tmp_path)


def test_table_marks_the_best_cell_in_bold():
    res = {"tasks": ["loho/t1"], "first_seed": 2_000_000, "methods": {
        "a": {"tasks": {"loho/t1": {"q_score": 0.5, "success": 0.25, "episodes": 4}}, "q_score": 0.5, "success": 0.25},
        "b": {"tasks": {"loho/t1": {"q_score": 0.75, "success": 0.0, "episodes": 4}}, "q_score": 0.75, "success": 0.0},
    }}
    table = write_table(res)
    assert "| a | 50.0 / **25.0** |" in table and "| b | **75.0** / 0.0 |" in table
    assert "Standard error" not in table  # results from before the errors were recorded
    res["methods"]["a"] |= {"q_score_se": 0.05, "success_se": 0.125}
    assert "Standard error of the averages: a ±5.0 / ±12.5." in write_table(res)


def test_the_standard_error_of_an_average_over_tasks():
    from hwm.evaluation.harness import average_se

    # One task of 4 episodes, 1 success: s^2 = 0.25, SE = sqrt(0.25 / 4) = 0.25.
    assert average_se([[1, 0, 0, 0]]) == 0.25
    # Two such tasks: the average's SE is sqrt(2 * 0.0625) / 2.
    assert abs(average_se([[1, 0, 0, 0], [0, 1, 0, 0]]) - (2 * 0.0625) ** 0.5 / 2) < 1e-12
    assert average_se([[1.0], [0.0]]) == 0.0  # one episode per task: no spread to measure


def test_subtask_outcomes_split_by_the_step_before(tmp_path):
    from hwm.evaluation.report import subtask_outcomes, write_subtask_table

    trace = tmp_path / "a.jsonl"
    trace.write_text("\n".join([
        json.dumps({"event": "plan", "texts": []}),
        _subtask("(pick butter_1 table)", True, True),
        _subtask("(put-in butter_1 drawer_1)", True, False),  # the head fired, the object is not in
        _subtask("(pick chocolate_pudding_1 table)", False, False),  # after a failed step; step limit
        json.dumps({"event": "plan", "texts": []}),  # a replan: the next step counts as a fresh start
        _subtask("(pick chocolate_pudding_1 table)", True, True),
        json.dumps({"event": "subtask", "text": "dance", "action": None, "fired": False, "steps": 3,
                    "effect_holds": False}),
    ]) + "\n")
    out = subtask_outcomes([trace])
    assert out["pick table"] == {"n": 2, "done": 1.0, "head_fired_wrongly": 0.0, "step_limit": 0.0}
    assert out["put-in drawer_1"]["head_fired_wrongly"] == 1.0
    assert out["pick table (after a failed step)"] == {"n": 1, "done": 0.0, "head_fired_wrongly": 0.0,
                                                       "step_limit": 1.0}
    assert out["(no logical action)"]["n"] == 1
    assert "| m | put-in drawer_1 | 1 | 0% | 100% | 0% |" in write_subtask_table({"m": out})


def test_first_failures_name_the_step_before_and_how_it_ended(tmp_path):
    from hwm.evaluation.report import first_failures, write_first_failure_table

    traces = []
    for i, steps in enumerate([
        [_subtask("(pick butter_1 table)", True, True), _subtask("(put-in butter_1 drawer_1)", True, False),
         _subtask("(pick chocolate_pudding_1 table)", False, False)],  # only the first failure counts
        [_subtask("(pick butter_1 table)", False, False)],
        [_subtask("(pick butter_1 table)", True, True), _subtask("(put-in butter_1 drawer_1)", True, False)],
        [_subtask("(pick butter_1 table)", True, True)],  # no failure
    ]):
        traces.append(tmp_path / f"{i}.jsonl")
        traces[-1].write_text("\n".join([json.dumps({"event": "plan", "texts": []}), *steps]) + "\n")
    out = first_failures(traces)
    assert out == {"put-in drawer_1 after pick table: head fired, effect missing": 2,
                   "pick table after the start: step limit": 1}
    assert next(iter(out)).startswith("put-in")  # most frequent first
    assert "| m | pick table after the start: step limit | 1 |" in write_first_failure_table({"m": out})


def test_the_first_subtask_is_split_by_whether_the_plan_begins_as_the_reference_does(tmp_path):
    from hwm.evaluation.harness import _reference_first_action
    from hwm.evaluation.report import first_subtask_by_order, write_first_subtask_order_table

    ref = _reference_first_action("loho/t1")
    assert ref is not None and ref.startswith("(") and _reference_first_action("no/such_task") is None
    traces = []
    for i, steps in enumerate([
        [_subtask(ref, True, True), _subtask("(put-in butter_1 drawer_1)", True, False)],  # later steps don't count
        [_subtask(ref, False, False)],
        [_subtask("(pick chocolate_pudding_1 table)", True, True)],
        [],  # no subtask ran (no plan)
    ]):
        traces.append((tmp_path / f"{i}.jsonl", ref))
        traces[-1][0].write_text("\n".join([json.dumps({"event": "plan", "texts": []}), *steps]) + "\n")
    out = first_subtask_by_order([*traces, (traces[0][0], None)])  # a task without a reference plan is left out
    assert out == {"the reference plan's first action": {"n": 2, "holds": 1},
                   "another first action": {"n": 1, "holds": 1}}
    assert "| m | another first action | 1 | 1 (100%) |" in write_first_subtask_order_table({"m": out})


def test_grasp_endings_read_how_a_failed_pick_ended_from_the_gripper_poses(tmp_path):
    from hwm.evaluation.report import grasp_ending, grasp_endings, write_grasp_ending_table

    obj = [0.10, -0.30, 0.02, 0.9]

    def pick(poses, end=obj, ok=False, action="(pick butter_2 table)"):
        return {"event": "subtask", "action": action, "text": action, "fired": False, "steps": len(poses),
                "effect_holds": ok, "gripper": poses, "target_start": obj, "target_end": end}

    hover = [[0.10 + 0.01 * (i % 2), -0.30, 0.09, -0.7, 0.08] for i in range(300)]  # over it, 7 cm up
    late = hover[:200] + [[0.10, -0.30, 0.03, -0.7, 0.05]] * 10
    down = [[0.5 - 0.004 * i, -0.30, 0.3 - 0.0028 * i, 0.0, 0.08] for i in range(100)] + \
        [[0.10, -0.30, 0.025, 0.0, 0.02]] * 20  # came down, closed on nothing
    stuck = [[0.045, 0.22, 0.117, 0.6, 0.07]] * 150  # pressed against the cabinet's top
    away = [[0.40 - 0.001 * i, 0.10, 0.3, 0.0, 0.08] for i in range(150)]
    assert grasp_ending(pick(hover)) == "hovered above it"
    assert grasp_ending(pick(late)) == "hovered above it"  # came down only at the end
    assert grasp_ending(pick(down)) == "came down, no hold"
    assert grasp_ending(pick(stuck)) == "stalled away from it"
    assert grasp_ending(pick(away)) == "never settled over it"
    assert grasp_ending(pick(down, end=[0.16, -0.30, 0.02, 2.0])) == "object pushed away"
    assert grasp_ending(pick(hover, ok=True)) is None  # it held
    assert grasp_ending(pick(hover, action="(place butter_2 wooden_tray_1)")) is None  # not a grasp
    assert grasp_ending({"event": "subtask", "action": "(pick butter_2 table)", "effect_holds": False}) is None
    trace = tmp_path / "t.jsonl"
    trace.write_text("\n".join(json.dumps(e) for e in [pick(hover), pick(stuck), pick(hover)]) + "\n")
    out = grasp_endings([trace])
    assert out == {"stalled away from it": 1, "hovered above it": 2}
    assert "| m | hovered above it | 2 |" in write_grasp_ending_table({"m": out})


def test_place_endings_say_where_a_failed_place_left_its_object(tmp_path):
    from hwm.evaluation.report import place_ending, place_endings, write_place_ending_table

    def step(action, ok, state, touches=()):
        return {"event": "subtask", "action": action, "text": action, "fired": True, "effect_holds": ok,
                "true_state": state, "target_touches": list(touches)}

    place = "(place butter_1 wooden_tray_1)"
    stacked = step(place, False, "(handempty) (on alphabet_soup_1 wooden_tray_1)", ["alphabet_soup_1"])
    dropped = step(place, False, "(handempty) (on butter_1 table)")
    rim = step(place, False, "(handempty) (on alphabet_soup_1 table)")
    held = step(place, False, "(grasped butter_1)")
    basket = step(place, False, "(handempty) (in butter_1 basket_1)")
    assert place_ending(stacked) == "on another object"
    assert place_ending(dropped) == "dropped on the table"
    assert place_ending(rim) == "resting on nothing (tilted, on a rim)"
    assert place_ending(held) == "still held"
    assert place_ending(basket) == "in or on another place"
    assert place_ending(dropped, prev_ok=False) == "the step before failed"
    assert place_ending(step(place, True, "(handempty) (on butter_1 wooden_tray_1)")) is None  # it held
    assert place_ending(step("(pick butter_1 table)", False, "(handempty) (on butter_1 table)")) is None
    assert place_ending({k: v for k, v in stacked.items() if k != "target_touches"}) is None  # an older trace
    pick_failed = step("(pick butter_1 table)", False, "(handempty) (on butter_1 table)")
    trace = tmp_path / "t.jsonl"
    trace.write_text("\n".join(json.dumps(e) for e in [
        {"event": "plan"}, stacked, {"event": "plan"}, pick_failed, dropped]) + "\n")
    assert place_endings([trace]) == {"the step before failed": 1, "on another object": 1}
    assert "| m | on another object | 1 |" in write_place_ending_table({"m": place_endings([trace])})


def test_retry_outcomes_count_the_subtasks_started_over_and_the_grasps_a_retry_undid(tmp_path):
    from hwm.evaluation.report import RETRY_BEGAN_HOLDING, retry_outcomes, write_retry_table

    def sub(action, ok, retries):
        return {"event": "subtask", "action": action, "text": action, "fired": ok, "effect_holds": ok,
                "retries": retries}

    pick, close = "(pick butter_1 table)", "(close-drawer drawer_1)"
    trace = tmp_path / "t.jsonl"
    trace.write_text("\n".join(json.dumps(e) for e in [
        {"event": "retry", "index": 0, "attempt": 1, "effect_holds": False}, sub(pick, True, 1),
        {"event": "retry", "index": 1, "attempt": 1, "effect_holds": True},
        {"event": "retry", "index": 1, "attempt": 2, "effect_holds": False}, sub(close, False, 2),
        sub(pick, True, 0)]) + "\n")
    out = retry_outcomes([trace])
    assert out == {RETRY_BEGAN_HOLDING: 1, "close-drawer drawer_1, 2 retries: effect missing": 1,
                   "pick table, 1 retry: effect held": 1}
    assert "| m | pick table, 1 retry: effect held | 1 |" in write_retry_table({"m": out})
    older = tmp_path / "old.jsonl"  # traces before retries existed have no such field: nothing to count
    older.write_text(json.dumps({k: v for k, v in sub(pick, False, 0).items() if k != "retries"}) + "\n")
    assert retry_outcomes([older]) == {}
