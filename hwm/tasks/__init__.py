"""The task suite as data files (LIBERO-LoHo, longer held-out goals, short training tasks) and a random problem
generator."""

from hwm.tasks.generator import GeneratedProblem, random_problem
from hwm.tasks.spec import (
    BENCHMARK_SUITES,
    TaskSpec,
    benchmark_goals,
    expand_tasks,
    list_suites,
    list_tasks,
    load_task,
    load_task_file,
    parse_task,
)

__all__ = [
    "BENCHMARK_SUITES", "GeneratedProblem", "TaskSpec", "benchmark_goals", "expand_tasks", "list_suites",
    "list_tasks", "load_task", "load_task_file", "parse_task", "random_problem",
]
