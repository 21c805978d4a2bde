"""The task suite as data files (LIBERO-LoHo, short training tasks) and a random problem generator."""

from hwm.tasks.generator import GeneratedProblem, random_problem
from hwm.tasks.spec import TaskSpec, list_tasks, load_task, load_task_file, parse_task

__all__ = [
    "GeneratedProblem", "TaskSpec", "list_tasks", "load_task", "load_task_file", "parse_task",
    "random_problem",
]
