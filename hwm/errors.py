"""Errors that users see. Every message names the file, line, step or atom at fault."""

from __future__ import annotations


class HwmError(Exception):
    """Base class for errors caused by bad input (files, text, arguments), not by bugs."""


class DomainError(HwmError):
    """A PDDL domain or problem file is malformed or uses unsupported features."""


class CodecError(HwmError, ValueError):
    """Text that should be a canonical atom, state, action or plan is malformed."""


class TaskError(HwmError):
    """A task file is malformed or refers to unknown objects/predicates."""


class PlanError(HwmError):
    """A plan is invalid: an action's preconditions do not hold at some step."""


class PlanningFailed(HwmError):
    """The planner found no plan within its limits."""
