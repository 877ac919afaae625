"""Scripted task experts that operate the rig through the teleop path. Importing registers them."""

from teleop.experts import assemble_package as _assemble_package  # noqa: F401  (registers "assemble_package")
from teleop.experts import make_coffee as _make_coffee  # noqa: F401  (registers "make_coffee")
from teleop.experts import stack_cup as _stack_cup  # noqa: F401  (registers "stack_cup")
from teleop.experts.expert import ExpertOperator, TaskExpert
from teleop.experts.operator_script import Disturbances
from teleop.experts.registry import (
    expert_class,
    expert_cue_tasks,
    expert_takeover_tasks,
    expert_tasks,
    make_expert,
    register_expert,
)

__all__ = [
    "Disturbances",
    "ExpertOperator",
    "TaskExpert",
    "expert_class",
    "expert_cue_tasks",
    "expert_takeover_tasks",
    "expert_tasks",
    "make_expert",
    "register_expert",
]
