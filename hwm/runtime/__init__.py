"""The hierarchical runtime: one controller that runs H-WM and its baselines (docs/architecture.md)."""

from hwm.runtime.components import (
    ClassicalPlanner,
    ExpertPolicy,
    GroundTruthState,
    Planner,
    PlanOutput,
    StateEstimator,
    SubgoalModel,
    SubtaskPolicy,
)
from hwm.runtime.controller import EpisodeResult, Method, TraceLog, run_episode

__all__ = [
    "ClassicalPlanner", "EpisodeResult", "ExpertPolicy", "GroundTruthState", "Method", "PlanOutput", "Planner",
    "StateEstimator", "SubgoalModel", "SubtaskPolicy", "TraceLog", "run_episode",
]
