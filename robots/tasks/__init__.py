"""Simulated tasks with progress stages. Importing this package registers the built-in tasks."""

from robots.tasks import assemble_package as _assemble_package  # noqa: F401  (registers "assemble_package")
from robots.tasks import make_coffee as _make_coffee  # noqa: F401  (registers "make_coffee")
from robots.tasks import stack_cup as _stack_cup  # noqa: F401  (registers "stack_cup")
from robots.tasks.base import ProgressTracker, Task, TaskStatus
from robots.tasks.registry import make_task, register_task, task_names

__all__ = ["ProgressTracker", "Task", "TaskStatus", "make_task", "register_task", "task_names"]
