"""The built-in domain's action names and the groups of them that several layers reason about.

Each group is defined here once: the expert, the policies' data, the recovery and the failure reports
all ask "is this step a grasp / a place?" the same way. A step may be given as a ground action, its name
(``"put-in"``) or its canonical text (``"(put-in butter_1 drawer_1)"``).
"""

from __future__ import annotations

from hwm.logic.core import GroundAction

# The action names of the built-in domain (hwm/logic/assets/domain.pddl), in the domain's order.
PRIMITIVES = ("pick", "take-out", "place", "put-in", "open-drawer", "close-drawer")
GRASP_ACTIONS = frozenset({"pick", "take-out"})  # close the fingers on an object: afterwards it is held
PLACE_ACTIONS = frozenset({"place", "put-in"})  # let a held object go at a destination the subgoal names
DRAWER_ACTIONS = frozenset({"open-drawer", "close-drawer"})


def action_name(action: GroundAction | str) -> str:
    """The action name of a ground action, of an action name, or of an action's text ("(place a b)")."""
    if isinstance(action, GroundAction):
        return action.name
    text = action.strip().removeprefix("(")
    return text.split(maxsplit=1)[0].removesuffix(")") if text else ""


def is_grasp(action: GroundAction | str) -> bool:
    """Whether the step picks an object up (pick, take-out)."""
    return action_name(action) in GRASP_ACTIONS


def is_place(action: GroundAction | str) -> bool:
    """Whether the step puts a held object down somewhere (place, put-in)."""
    return action_name(action) in PLACE_ACTIONS


def is_drawer(action: GroundAction | str) -> bool:
    """Whether the step opens or closes a drawer."""
    return action_name(action) in DRAWER_ACTIONS
