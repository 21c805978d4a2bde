import pytest

from hwm.errors import PlanError
from hwm.logic import check_plan, parse_plan, parse_state, q_score, success, validate_plan
from hwm.tasks import load_task


@pytest.fixture
def t1():
    spec = load_task("loho/t1")
    return spec, spec.problem()


def test_check_plan_names_step_and_atom(t1):
    _, problem = t1
    plan = parse_plan("(pick butter_1 table) (pick chocolate_pudding_1 table)", problem)
    result = check_plan(problem, plan)
    assert not result.valid and result.failed_step == 1
    assert "step 2 (pick chocolate_pudding_1 table)" in result.message
    assert "(handempty)" in result.message
    with pytest.raises(PlanError, match="step 2"):
        validate_plan(problem, plan)


def test_check_plan_reports_missing_goal(t1):
    _, problem = t1
    plan = parse_plan("(pick butter_1 table) (put-in butter_1 drawer_1)", problem)
    result = check_plan(problem, plan)
    assert result.valid and not result.reaches_goal
    assert "(closed drawer_1)" in result.message and "chocolate_pudding_1" in result.message


def test_success_looks_at_the_final_state(t1):
    spec, problem = t1
    states = check_plan(problem, spec.reference_actions()).states
    assert success(states, spec.goal)
    assert not success(states[:-1], spec.goal)


def _states(problem, *texts):
    return [problem.init] + [parse_state(t, problem) for t in texts]


def test_q_score_full_partial_and_order(t1):
    spec, problem = t1
    ref = spec.reference_actions()
    full = check_plan(problem, ref).states
    assert q_score(full, ref).score == 1.0
    # Hand-made trace: butter picked and put in, pudding picked then dropped on the table.
    trace = _states(
        problem,
        "(grasped butter_1) (on butter_2 table) (on chocolate_pudding_1 table) (on black_bowl_1 table) "
        "(open drawer_1)",
        "(handempty) (in butter_1 drawer_1) (on butter_2 table) (on chocolate_pudding_1 table) "
        "(on black_bowl_1 table) (open drawer_1)",
        "(grasped chocolate_pudding_1) (in butter_1 drawer_1) (on butter_2 table) (on black_bowl_1 table) "
        "(open drawer_1)",
        "(handempty) (in butter_1 drawer_1) (on butter_2 table) (on chocolate_pudding_1 table) "
        "(on black_bowl_1 table) (open drawer_1)",
    )
    q = q_score(trace, ref)
    assert q.counted == (True, True, True, False, False)
    assert q.score == pytest.approx(3 / 5)
    assert q.times == (1, 2, 3, None, None)


def test_q_score_skips_a_missed_step_and_keeps_order(t1):
    spec, problem = t1
    ref = spec.reference_actions()
    # The drawer is closed right away (step 5 first), then nothing else happens.
    trace = _states(problem, "(handempty) (on butter_1 table) (on butter_2 table) "
                    "(on chocolate_pudding_1 table) (on black_bowl_1 table) (closed drawer_1)")
    q = q_score(trace, ref)
    assert q.counted == (False, False, False, False, True) and q.score == pytest.approx(0.2)


def test_q_score_initial_state_never_counts(t1):
    spec, problem = t1
    ref = spec.reference_actions()
    assert q_score([problem.init], ref).score == 0.0
    with pytest.raises(ValueError):
        q_score([problem.init], [])


def test_q_score_is_full_for_a_valid_plan_that_moves_objects_in_another_order():
    spec = load_task("loho/t2")
    problem = spec.problem()
    ref = spec.reference_actions()
    pairs = [ref[i:i + 2] for i in range(0, len(ref), 2)]  # (pick X, put-in X) per object
    other = [a for pair in reversed(pairs) for a in pair]
    states = check_plan(problem, other).states
    assert check_plan(problem, other).ok and other != ref
    assert q_score(states, ref).score == 1.0
    # Within one object the order still matters: putting X in before picking it is impossible, and
    # closing a drawer counts only after what goes into it.
    t1 = load_task("loho/t1")
    ref1 = t1.reference_actions()
    closed_first = check_plan(t1.problem(), [ref1[-1]]).states  # close the drawer, nothing else
    assert q_score(closed_first, ref1).counted == (False, False, False, False, True)
