"""The action-name groups in hwm.logic.primitives match the built-in domain."""

from hwm.logic import GroundAction, builtin_domain
from hwm.logic.primitives import (
    DRAWER_ACTIONS,
    GRASP_ACTIONS,
    PLACE_ACTIONS,
    PRIMITIVES,
    action_name,
    is_drawer,
    is_grasp,
    is_place,
)


def test_primitives_are_the_domain_actions():
    assert set(builtin_domain().actions) == set(PRIMITIVES) and len(set(PRIMITIVES)) == len(PRIMITIVES)
    groups = (GRASP_ACTIONS, PLACE_ACTIONS, DRAWER_ACTIONS)
    assert set().union(*groups) == set(PRIMITIVES)
    assert sum(len(g) for g in groups) == len(PRIMITIVES)  # disjoint


def test_a_step_is_recognised_from_its_name_text_or_ground_action():
    assert action_name("(put-in butter_1 drawer_1)") == "put-in" == action_name("put-in")
    assert action_name("(open-drawer drawer_1)") == "open-drawer"
    assert action_name("") == ""
    assert is_place("(place butter_1 table)") and is_place("put-in") and not is_place("(pick butter_1 table)")
    assert is_grasp("take-out") and not is_grasp("place")
    assert is_drawer("(close-drawer drawer_1)")
    empty = frozenset()
    step = GroundAction("take-out", ("butter_1", "drawer_1"), empty, empty, empty, empty)
    assert action_name(step) == "take-out" and is_grasp(step) and not is_place(step)
