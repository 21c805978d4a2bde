import pytest

from hwm.errors import PlanError
from hwm.logic import Atom, apply, builtin_domain, parse_state
from hwm.tasks import load_task


@pytest.fixture
def t1():
    return load_task("loho/t1").problem()


def test_domain_has_the_libero_vocabulary():
    d = builtin_domain()
    assert {"on", "in", "grasped", "handempty", "open", "closed"} <= set(d.predicates)
    assert set(d.actions) == {"pick", "take-out", "place", "put-in", "open-drawer", "close-drawer"}
    assert d.is_subtype("drawer", "container") and d.is_subtype("drawer", "region")
    assert not d.is_subtype("surface", "container")


def test_apply_adds_and_deletes(t1):
    pick = t1.action("pick", ("butter_1", "table"))
    assert pick.applicable(t1.init)
    x1 = apply(t1.init, pick)
    assert Atom("grasped", ("butter_1",)) in x1
    assert Atom("handempty") not in x1 and Atom("on", ("butter_1", "table")) not in x1
    # the rest of the state is untouched
    assert x1 - {Atom("grasped", ("butter_1",))} == t1.init - pick.delete


def test_negative_precondition_blocks_put_in_closed_drawer(t1):
    state = parse_state("(closed drawer_1) (grasped butter_1)")
    put = t1.action("put-in", ("butter_1", "drawer_1"))
    assert not put.applicable(state)
    with pytest.raises(PlanError, match=r"\(not \(closed drawer_1\)\)"):
        apply(state, put)


def test_applicable_lists_exactly_the_legal_actions(t1):
    names = sorted(str(a) for a in t1.applicable(t1.init))
    assert "(close-drawer drawer_1)" in names
    assert "(pick butter_1 table)" in names
    assert all(not n.startswith(("(place", "(put-in", "(open-drawer")) for n in names)


def test_action_errors_name_the_problem(t1):
    with pytest.raises(PlanError, match="unknown action 'pik'.*did you mean 'pick'"):
        t1.action("pik", ("butter_1", "table"))
    with pytest.raises(PlanError, match="takes 2 arguments"):
        t1.action("pick", ("butter_1",))
    with pytest.raises(PlanError, match="'drawer_1' is a drawer, but \\?s of pick must be a surface"):
        t1.action("pick", ("butter_1", "drawer_1"))


def test_candidate_atoms_are_type_correct(t1):
    atoms = t1.candidate_atoms()
    assert Atom("in", ("butter_1", "drawer_1")) in atoms
    assert Atom("in", ("butter_1", "table")) not in atoms  # table is a surface
    assert Atom("handempty") in atoms
