"""Task files are checked for types and consistency at load: one error line naming file, line and atoms."""

import logging
import warnings

import pytest

from hwm.cli import main
from hwm.errors import TaskError
from hwm.logic import check_plan, plan
from hwm.tasks import list_tasks, load_task

INIT = ["(handempty)", "(open drawer_1)", "(on butter_1 table)", "(on butter_2 table)"]
GOAL = ["(in butter_1 drawer_1)"]


def _text(init=INIT, goal=GOAL, extra="") -> str:
    # Line 9 holds the first init atom; the goal's atoms follow the init's.
    lines = ["name: mine/drawer", "scene: cabinet", "instruction: put the butter in the drawer", "objects:",
             "  movable: [butter_1, butter_2]", "  surface: [table]", "  drawer: [drawer_1]", "init:"]
    lines += [f"  - {a}" for a in init] + ["goal:" + ("" if goal else " []")] + [f"  - {a}" for a in goal]
    return "\n".join(lines) + "\n" + extra


def _write(tmp_path, text: str):
    path = tmp_path / "task.yaml"
    path.write_text(text)
    return path


def _refused(tmp_path, text: str) -> str:
    with pytest.raises(TaskError) as info:
        load_task(str(_write(tmp_path, text)))
    message = str(info.value)
    assert "\n" not in message and "task.yaml" in message
    return message


def test_the_base_task_loads(tmp_path):
    spec = load_task(str(_write(tmp_path, _text())))
    assert len(plan(spec.problem())) == 2


# -------------------------------------------------------------------- mutually exclusive atoms
# case -> (a consistent init but for the last atom, the goal atoms at fault, the atoms named)
CONTRADICTIONS = {
    "drawer open and closed": ([*INIT, "(closed drawer_1)"], ["(open drawer_1)", "(closed drawer_1)"],
                               "(closed drawer_1) and (open drawer_1)"),
    "held while the hand is empty": ([*INIT[:2], "(on butter_2 table)", "(grasped butter_1)"],
                                     ["(handempty)", "(grasped butter_1)"],
                                     "(grasped butter_1) and (handempty)"),
    "one object in two places": ([*INIT, "(in butter_1 drawer_1)"], ["(on butter_1 table)", "(in butter_1 drawer_1)"],
                                 "(in butter_1 drawer_1) and (on butter_1 table)"),
    "two objects held": (["(open drawer_1)", "(grasped butter_1)", "(grasped butter_2)"],
                         ["(grasped butter_1)", "(grasped butter_2)"], "(grasped butter_1) and (grasped butter_2)"),
}


@pytest.mark.parametrize("case", sorted(CONTRADICTIONS))
def test_contradictory_init_is_refused(tmp_path, case):
    init, _, named = CONTRADICTIONS[case]
    message = _refused(tmp_path, _text(init=init))
    assert f"task.yaml:{9 + len(init) - 1}: init: {named} cannot both hold" in message


@pytest.mark.parametrize("case", sorted(CONTRADICTIONS))
def test_contradictory_goal_is_refused(tmp_path, case):
    _, goal, named = CONTRADICTIONS[case]
    message = _refused(tmp_path, _text(goal=goal))
    assert f"task.yaml:{9 + len(INIT) + 2}: goal: {named} cannot both hold" in message


def test_an_atom_listed_twice_is_refused(tmp_path):
    message = _refused(tmp_path, _text(init=[*INIT, "(handempty)"]))
    assert "task.yaml:13: init: (handempty) listed twice" in message


# -------------------------------------------------------------------- goal and plan_length
def test_an_empty_goal_is_refused(tmp_path):
    assert "task.yaml:13: goal is empty" in _refused(tmp_path, _text(goal=[]))


def test_a_goal_true_at_the_start_is_a_warning(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="hwm.tasks.spec"):
        spec = load_task(str(_write(tmp_path, _text(goal=["(open drawer_1)"]))))
    assert spec.goal <= spec.init
    [record] = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert "task.yaml" in record.getMessage() and "(open drawer_1) already holds at the start" in record.getMessage()


@pytest.mark.parametrize(
    "value, goal, named",
    [
        ("-1", GOAL, "field plan_length must be a non-negative integer, got int -1"),
        ("'2'", GOAL, "field plan_length must be a non-negative integer, got the string '2'"),
        ("2.5", GOAL, "got float 2.5"),
        ("true", GOAL, "got the boolean true"),
        ("0", GOAL, "plan_length 0 but the goal does not hold at the start: missing (in butter_1 drawer_1)"),
        ("3", ["(open drawer_1)"], "plan_length 3 but the goal already holds at the start"),
    ],
)
def test_plan_length_out_of_range_is_refused(tmp_path, value, goal, named):
    message = _refused(tmp_path, _text(goal=goal, extra=f"plan_length: {value}\n"))
    assert f"task.yaml:{9 + len(INIT) + len(goal) + 1}: " in message and named in message


def test_plan_length_zero_fits_a_goal_true_at_the_start(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="hwm.tasks.spec"):
        spec = load_task(str(_write(tmp_path, _text(goal=["(open drawer_1)"], extra="plan_length: 0\n"))))
    assert spec.plan_length == 0


# -------------------------------------------------------------------- field types and encoding
def test_movable_42_names_the_field_and_type(tmp_path):
    message = _refused(tmp_path, _text().replace("  movable: [butter_1, butter_2]", "  movable: 42"))
    assert message == (f"{tmp_path / 'task.yaml'}:5: field objects.movable must be a list of object names, "
                       "got int 42")


@pytest.mark.parametrize(
    "old, new, named",
    [
        ("name: mine/drawer", "name: 42", "task.yaml:1: field name must be a non-empty string, got int 42"),
        ("scene: cabinet", "scene: [cabinet]", "task.yaml:2: field scene must be a non-empty string, got a list"),
        ("instruction: put the butter in the drawer", "instruction: yes",
         "task.yaml:3: field instruction must be a non-empty string, got the boolean true"),
        ("objects:\n  movable: [butter_1, butter_2]\n  surface: [table]\n  drawer: [drawer_1]\n",
         "objects: [butter_1]\n", "task.yaml:4: field objects must be a mapping from a type"),
        ("  surface: [table]", "  surface: [table, 7]", "task.yaml:6: field objects.surface[2] must be one of "
         "object names, got int 7"),
        ("  surface: [table]", "  surface: [Table]", "task.yaml:6: object name 'Table' is not a valid name"),
        ("init:\n", "init: (handempty)\n", "task.yaml:8: field init must be a list of atoms"),
        ("  - (in butter_1 drawer_1)", "  - 5", "task.yaml:13: field goal[1] must be one of atoms"),
        ("goal:", "description: null\ngoal:", None),
        ("goal:", "description: 3\ngoal:", "task.yaml:13: field description must be a non-empty string, got int 3"),
        ("goal:", "layout: [butter_1]\ngoal:", "task.yaml:13: field layout must be a mapping from an object"),
        ("goal:", "layout:\n  butter_1: 1\ngoal:", "task.yaml:14: field layout.butter_1 must be a non-empty string"),
        ("goal:", "reference_plan: (pick butter_1 table)\ngoal:",
         "task.yaml:13: field reference_plan must be a list of actions"),
        ("goal:", "goal: []\ngoal:", "task.yaml:14: malformed YAML: key 'goal' given twice (first at line 13)"),
    ],
)
def test_every_field_is_type_checked(tmp_path, old, new, named):
    text = _text()
    assert old in text
    if named is None:  # an optional field left empty means the field is absent
        load_task(str(_write(tmp_path, text.replace(old, new, 1))))
        return
    assert named in _refused(tmp_path, text.replace(old, new, 1))


def test_a_file_that_is_not_utf8_is_refused(tmp_path):
    path = tmp_path / "task.yaml"
    path.write_bytes(_text().replace("put the butter", "put the b\xfctter").encode("latin-1"))
    with pytest.raises(TaskError) as info:
        load_task(str(path))
    assert str(info.value).startswith(f"{path}: not UTF-8 text (byte 0xfc")


# -------------------------------------------------------------------- the shipped suite
@pytest.mark.parametrize("name", list_tasks())
def test_every_shipped_task_loads_cleanly_and_is_solvable(name, caplog):
    with caplog.at_level(logging.WARNING), warnings.catch_warnings():
        warnings.simplefilter("error")
        spec = load_task(name)
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    problem = spec.problem()
    result = plan(problem)
    assert check_plan(problem, result.actions).ok
    assert spec.plan_length is None or len(result) == spec.plan_length


# -------------------------------------------------------------------- the command line
HELD_AND_EMPTY = ["(handempty)", "(open drawer_1)", "(grasped butter_1)", "(on butter_2 table)"]


def test_plan_on_a_contradictory_task_is_an_error_line(tmp_path, capsys):
    path = _write(tmp_path, _text(init=HELD_AND_EMPTY))
    assert main(["plan", "--task", str(path)]) == 2
    err = capsys.readouterr().err
    assert "hwm plan: error:" in err and "(grasped butter_1) and (handempty)" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_check_of_a_double_grasp_is_an_error_line(tmp_path, capsys):
    # With (handempty) next to (grasped butter_1), (pick butter_2 table) would hold two objects.
    path = _write(tmp_path, _text(init=HELD_AND_EMPTY))
    assert main(["check", "--task", str(path), "--plan", "(pick butter_2 table)"]) == 2
    err = capsys.readouterr().err
    assert "hwm check: error:" in err and "(grasped butter_1) and (handempty) cannot both hold" in err
    assert "Traceback" not in err
