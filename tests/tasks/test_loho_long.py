"""The loho-long suite: longer goals in the LoHo scenes that no training data may contain."""

from pathlib import Path

import yaml

from hwm.logic import plan
from hwm.logic.codec import format_atom
from hwm.logic.core import apply
from hwm.logic.validate import check_plan
from hwm.sim.backends import task_names
from hwm.tasks import benchmark_goals, expand_tasks, list_suites, list_tasks, load_task
from hwm.training.recipe import load_recipe

RECIPES = Path(__file__).resolve().parents[2] / "recipes"


def test_goals_are_long_new_and_in_the_loho_scenes():
    long = list_tasks("loho-long")
    assert len(long) >= 5 and "loho-long" in list_suites()
    trained = [load_task(n) for n in list_tasks("loho") + list_tasks("short")]
    seen = set()  # every symbolic state a training task's reference plan passes through
    for t in trained:
        state = t.init
        seen.add(state)
        for a in t.reference_actions():
            state = apply(state, a)
            seen.add(state)
    for name in long:
        spec = load_task(name)
        assert 7 <= spec.plan_length <= 10, name
        assert spec.goal not in {t.goal for t in trained}, name
        assert spec.scene in {t.scene for t in trained}, name  # a LoHo scene: the models know every object in it
        actions = spec.reference_actions()
        assert check_plan(spec.problem(), actions).ok, name
        assert len(plan(spec.problem())) == spec.plan_length == len(actions), name  # the reference plan is optimal
        state = spec.init
        for a in actions:
            state = apply(state, a)
        assert state not in seen, name  # it ends in a state no training plan reaches


def test_the_suite_needs_no_new_label_or_word():
    # The state estimator's atoms and the world models' symbols are unions over the built-in tasks: loho-long may
    # add none, or a shipped model would read the new suite with a label space it was not trained on.
    trained = [load_task(n) for n in list_tasks("loho") + list_tasks("short")]
    atoms = {format_atom(a) for t in trained for a in t.problem().candidate_atoms()}
    names = {o for t in trained for o in t.objects}
    for name in list_tasks("loho-long"):
        spec = load_task(name)
        assert {format_atom(a) for a in spec.problem().candidate_atoms()} <= atoms, name
        assert set(spec.objects) <= names, name


def test_no_recipe_trains_on_the_suite():
    long = set(list_tasks("loho-long"))
    long_goals = {load_task(n).goal for n in long}
    assert long_goals <= benchmark_goals()  # the trace generator skips these goals
    recipes = sorted(RECIPES.glob("*.yaml"))
    assert recipes
    for path in recipes:
        recipe = load_recipe(path)
        for st in recipe.stages.values():
            spec = st.spec
            tasks = getattr(spec, "tasks", None)
            if tasks is not None:
                named = task_names(",".join(tasks if isinstance(tasks, list) else [tasks]))  # LIBERO's too
                assert not long & set(named), (path.name, st.name)
            for case in getattr(spec, "cases", None) or []:
                assert case.rsplit(":", 1)[0] not in long, (path.name, st.name)
        assert "loho-long" not in yaml.safe_dump(yaml.safe_load(path.read_text())), path.name


def test_suites_expand_in_order_and_typos_fail_early():
    assert expand_tasks("loho-long") == list_tasks("loho-long")
    assert expand_tasks("loho/t1, loho-long/l1") == ["loho/t1", "loho-long/l1"]
    import pytest

    from hwm.errors import TaskError

    with pytest.raises(TaskError, match="loho-lng"):
        expand_tasks("loho-lng")
    with pytest.raises(TaskError, match="no task"):
        expand_tasks(" , ")
