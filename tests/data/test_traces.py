import json
import random

import pytest

from hwm.data.trace_gen import TraceJob, benchmark_goals, generate_traces
from hwm.data.traces import (
    action_to_sentence,
    apply_effects,
    read_jsonl,
    search_prompt,
    sentence_to_action,
    traces_for_plan,
    with_missing,
)
from hwm.errors import HwmError
from hwm.logic import check_plan, format_state, parse_action, parse_plan, parse_state, plan
from hwm.tasks import load_task, random_problem


def _fields(completion: str) -> dict[str, str]:
    return dict(part.strip().split(": ", 1) for part in completion.split(" | "))


@pytest.fixture(scope="module")
def t5_records():
    spec = load_task("loho/t5")
    return spec, list(traces_for_plan(spec.problem(), spec.reference_actions(), random.Random(9_000_000),
                                      negatives_per_step=3))


def test_search_records_follow_the_plan_and_the_domain(t5_records):
    spec, records = t5_records
    problem = spec.problem()
    search = [r for r in records if r.kind == "search"]
    assert len(search) == 7
    state = problem.init
    for k, rec in enumerate(search):
        assert rec.prompt == search_prompt(problem, state)
        f = _fields(rec.completion)
        action = parse_action(f["action"], problem)
        assert action.applicable(state)
        nxt = apply_effects(state, parse_state(f["add"], problem), parse_state(f["del"], problem))
        assert nxt == action.apply(state)
        assert parse_state(f["missing"]) == problem.goal - nxt
        assert rec.meta["left"] == 7 - k - 1
        state = nxt


def test_the_missing_line_lists_the_goal_atoms_the_state_lacks(t5_records):
    spec, records = t5_records
    problem = spec.problem()
    seen = set()
    for rec in records:
        if rec.kind not in ("search", "judge"):
            continue
        text = with_missing(rec.prompt)
        lines = dict(line.split(" ", 1) for line in text.splitlines() if " " in line)
        state = parse_state(lines["<state>"], problem)
        missing = problem.goal - state
        assert lines["<missing>"] == format_state(missing)  # "(none)" when nothing is missing
        assert text.splitlines()[3].startswith("<missing> ")  # right after the state line
        assert with_missing(text) == text  # once only
        seen.add(len(missing))
    assert seen == {1, 2, 3, 4}  # along the plan the goal fills up (t5: 4 goal atoms)
    assert with_missing("<state> (handempty)\n<propose>") == "<state> (handempty)\n<propose>"


def test_judge_negatives_carry_correct_verdicts(t5_records):
    spec, records = t5_records
    problem = spec.problem()
    verdicts = {}
    for rec in (r for r in records if r.kind == "judge"):
        lines = dict(line.split(" ", 1) for line in rec.prompt.splitlines() if " " in line)
        state = parse_state(lines["<state>"], problem)
        action = parse_action(lines["<action>"], problem)
        add, delete = parse_state(lines["<add>"], problem), parse_state(lines["<del>"], problem)
        proposed = apply_effects(state, add, delete)
        f = _fields(rec.completion)
        verdicts[f["verdict"]] = verdicts.get(f["verdict"], 0) + 1
        if f["verdict"] == "inapplicable":
            assert not action.applicable(state)
        elif f["verdict"] == "inconsistent":
            assert action.applicable(state) and proposed != action.apply(state)
        else:
            assert action.applicable(state) and proposed == action.apply(state)
            left = len(plan(problem, init=proposed))
            assert int(f["left"]) == left
            if f["verdict"] == "detour":
                remaining_before = len(plan(problem, init=state))
                assert left >= remaining_before  # a detour does not bring the goal closer
    assert set(verdicts) == {"ok", "detour", "inapplicable", "inconsistent"}


def test_detour_records_start_off_plan_and_take_an_optimal_step():
    spec = load_task("loho/t5")
    problem = spec.problem()
    ref = spec.reference_actions()
    on_plan = [problem.init]
    for a in ref:
        on_plan.append(a.apply(on_plan[-1]))
    records = list(traces_for_plan(problem, ref, random.Random(3), negatives_per_step=0, detours=1.0))
    detours = [r for r in records if r.meta.get("detour")]
    assert len([r for r in detours if r.kind == "search"]) >= 4  # most steps yield one
    for rec in (r for r in detours if r.kind == "search"):
        lines = dict(line.split(" ", 1) for line in rec.prompt.splitlines() if " " in line)
        state = parse_state(lines["<state>"], problem)
        assert state not in on_plan
        f = _fields(rec.completion)
        action = parse_action(f["action"], problem)
        assert action.applicable(state)
        # the labelled step is optimal from the off-plan state: one step less to go after it
        assert len(plan(problem, init=action.apply(state))) == len(plan(problem, init=state)) - 1 == rec.meta["left"]
    # without detours the records never leave the plan
    plain = list(traces_for_plan(problem, ref, random.Random(3), negatives_per_step=0))
    assert not any(r.meta.get("detour") for r in plain)


def test_plan_records_and_language_baseline(t5_records):
    spec, records = t5_records
    problem = spec.problem()
    sym = next(r for r in records if r.kind == "plan" and r.meta["style"] == "symbolic")
    assert check_plan(problem, parse_plan(sym.completion.strip(), problem)).ok
    lang = next(r for r in records if r.kind == "plan" and r.meta["style"] == "language")
    assert "1. pick up the butter 2 from the table." in lang.completion
    for a in spec.reference_actions():
        assert sentence_to_action(action_to_sentence(a), problem) == a
    assert sentence_to_action("juggle the butter", problem) is None


def test_traces_are_deterministic():
    g = random_problem(9_000_200, 8, 12)
    make = lambda: [r.to_json() for r in traces_for_plan(g.spec.problem(), g.solution.actions,
                                                         random.Random(1))]
    assert make() == make()


def test_generation_resumes_and_keeps_loho_goals_out(tmp_path):
    job = TraceJob(out=str(tmp_path / "tr"), seed_start=9_000_300, n_problems=6, min_steps=2,
                   max_steps=6, shard_size=3, include_short_tasks=False)
    info = generate_traces(job, workers=1)
    assert info["complete"] and info["files"] == ["shard-00000.jsonl", "shard-00001.jsonl"]
    first = (tmp_path / "tr" / "shard-00001.jsonl").read_text()
    (tmp_path / "tr" / "shard-00001.jsonl").unlink()  # as if killed before this shard finished
    again = generate_traces(job, workers=1)
    assert again["records"] == info["records"]
    assert (tmp_path / "tr" / "shard-00001.jsonl").read_text() == first
    records = read_jsonl(tmp_path / "tr" / "shard-00000.jsonl")
    goals = {r.prompt.split("<goal> ")[1].split("\n")[0] for r in records}
    assert not goals & {format_state(g) for g in benchmark_goals()}
    with pytest.raises(HwmError, match="other settings"):
        generate_traces(TraceJob(**{**job.__dict__, "n_problems": 7}), workers=1)


def test_traces_of_named_libero_tasks_carry_their_words_and_rerun_alike(tmp_path):
    """A LIBERO task's plan as traces (no LIBERO install needed): its objects and turn-on reach the records."""
    job = TraceJob(out=str(tmp_path / "tr"), seed_start=9_000_300, n_problems=0, include_short_tasks=False,
                   tasks=("libero-10/t3", "libero-loho/t1"))
    info = generate_traces(job, workers=1)
    assert info["files"] == ["tasks.jsonl"] and info["records"] > 0
    records = read_jsonl(tmp_path / "tr" / "tasks.jsonl")
    assert {r.meta["source"] for r in records} == {"libero-10/t3", "libero-loho/t1"}
    text = " ".join(r.prompt + r.completion for r in records)
    assert "(turn-on flat_stove_1)" in text and "moka_pot_1" in text
    assert generate_traces(job, workers=1)["records"] == info["records"]  # the same job again: nothing changes


def test_malformed_trace_file_names_the_line(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text(json.dumps({"kind": "search", "prompt": "p", "completion": "c"}) + "\n{oops\n")
    with pytest.raises(HwmError, match="bad.jsonl:2: malformed trace record"):
        read_jsonl(path)
