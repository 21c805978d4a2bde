import pytest

from hwm.errors import TaskError
from hwm.logic import plan
from hwm.tasks import list_tasks, load_task

LOHO_LENGTHS = {"loho/t1": 5, "loho/t2": 6, "loho/t3": 6, "loho/t4": 6, "loho/t5": 7}


def test_loho_suite_matches_the_paper():
    assert list_tasks("loho") == sorted(LOHO_LENGTHS)
    for name, length in LOHO_LENGTHS.items():
        spec = load_task(name)
        assert spec.plan_length == length == len(spec.reference_plan)
        assert len(plan(spec.problem())) == length  # the reference plan is optimal
    t1, t5 = load_task("loho/t1"), load_task("loho/t5")
    assert "(open drawer_1)" in {str(a) for a in t1.init}  # the drawer starts open
    assert t1.layout == {"butter_1": "front", "butter_2": "back"}
    assert {str(a) for a in t5.goal} >= {"(in butter_2 drawer_1)", "(on black_bowl_1 cabinet_top_1)"}


def test_short_tasks_are_short_and_never_a_loho_goal():
    short = list_tasks("short")
    assert len(short) >= 20
    loho_goals = {load_task(n).goal for n in LOHO_LENGTHS}
    loho_scenes = {load_task(n).scene for n in LOHO_LENGTHS}
    for name in short:
        spec = load_task(name)
        assert 1 <= spec.plan_length <= 3
        assert spec.goal not in loho_goals
        assert spec.scene in loho_scenes  # the same scenes as the benchmark


def _write(tmp_path, text):
    path = tmp_path / "task.yaml"
    path.write_text(text)
    return path


GOOD = """name: mine/x
scene: basket
instruction: put the butter in the basket
objects:
  movable: [butter_1]
  surface: [table]
  container: [basket_1]
init:
  - (handempty)
  - (on butter_1 table)
goal:
  - (in butter_1 basket_1)
"""


def test_a_user_task_file_loads(tmp_path):
    spec = load_task(str(_write(tmp_path, GOOD)))
    assert len(plan(spec.problem())) == 2


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("  - (on butter_1 table)", "  - (on buter_1 table)", r"task.yaml:10: .*unknown object 'buter_1'"),
        ("  - (in butter_1 basket_1)", "  - (in butter_1 basket_1", r"task.yaml:12: .*malformed atom"),
        ("  container: [basket_1]", "  box: [basket_1]", r"task.yaml:7: unknown type 'box'"),
        ("scene: basket", "scene: basket\nlayot: {}", r"unknown key 'layot'"),
        ("instruction: put the butter in the basket\n", "", "missing key"),
        ("  - (handempty)\n", "  - (handempty\n", "task.yaml:9"),
        ("goal:", "goal: [\n", "malformed YAML"),
        ("scene: basket", "scene: basket\ndomain: kitchen", r"task.yaml:3: no built-in domain 'kitchen'; the built-in "
         r"domains are libero, tabletop"),
        ("  container: [basket_1]", "  container: [basket_1]\n  stove: [flat_stove_1]",
         r"task.yaml:8: unknown type 'stove'"),  # a stove needs `domain: libero`
    ],
)
def test_bad_task_files_name_file_and_line(tmp_path, old, new, message):
    assert old in GOOD
    with pytest.raises(TaskError, match=message):
        load_task(str(_write(tmp_path, GOOD.replace(old, new, 1))))


def test_a_task_file_picks_the_libero_domain(tmp_path):
    text = GOOD.replace("scene: basket", "scene: basket\ndomain: libero").replace(
        "  container: [basket_1]", "  container: [basket_1]\n  stove: [flat_stove_1]").replace(
        "  - (in butter_1 basket_1)", "  - (in butter_1 basket_1)\n  - (turned-on flat_stove_1)")
    spec = load_task(str(_write(tmp_path, text)))
    assert spec.domain_name == "libero"
    steps = [str(a) for a in plan(spec.problem()).actions]
    assert len(steps) == 3 and "(turn-on flat_stove_1)" in steps


def test_invalid_reference_plan_names_the_step(tmp_path):
    text = GOOD + "reference_plan:\n  - (put-in butter_1 basket_1)\n"
    with pytest.raises(TaskError, match=r"step 1 \(put-in butter_1 basket_1\).*\(grasped butter_1\)"):
        load_task(str(_write(tmp_path, text)))


def test_unknown_task_name_suggests():
    with pytest.raises(TaskError, match="unknown task 'loho/t9'"):
        load_task("loho/t9")
