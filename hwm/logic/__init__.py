"""Symbolic layer: PDDL domain, states and actions, text codec, planner, plan checks, metrics."""

from hwm.logic.codec import (
    format_action,
    format_atom,
    format_plan,
    format_state,
    parse_action,
    parse_atom,
    parse_plan,
    parse_state,
)
from hwm.logic.core import Atom, Domain, GroundAction, Problem, apply
from hwm.logic.metrics import q_score, success
from hwm.logic.pddl_io import builtin_domain, load_domain, load_problem, problem_to_pddl
from hwm.logic.planner import PlanResult, plan
from hwm.logic.validate import PlanCheck, check_plan, validate_plan

__all__ = [
    "Atom", "Domain", "GroundAction", "PlanCheck", "PlanResult", "Problem", "apply",
    "builtin_domain", "check_plan", "format_action", "format_atom", "format_plan", "format_state",
    "load_domain", "load_problem", "parse_action", "parse_atom", "parse_plan", "parse_state",
    "plan", "problem_to_pddl", "q_score", "success", "validate_plan",
]
