"""Experts registered by task name, so that ``--operator scripted`` finds the one for ``--task``."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from robots.errors import ConfigError

if TYPE_CHECKING:
    from teleop.experts.expert import TaskExpert

_EXPERTS: dict[str, type] = {}


def register_expert(task: str) -> Callable[[type], type]:
    """Class decorator: ``@register_expert("stack_cup")``."""

    def deco(cls: type) -> type:
        if task in _EXPERTS:
            raise ConfigError(f"an expert for task {task!r} is already registered")
        _EXPERTS[task] = cls
        return cls

    return deco


def expert_tasks() -> list[str]:
    return sorted(_EXPERTS)


def expert_takeover_tasks() -> list[str]:
    """Tasks whose expert can take the robot over mid-task (after a policy: ``TaskExpert.takeover``)."""
    return sorted(t for t, cls in _EXPERTS.items() if getattr(cls, "supports_takeover", False))


def expert_cue_tasks() -> list[str]:
    """Tasks whose expert has a takeover cue (``TaskExpert.takeover_cue``: a failure state it steps in on)."""
    from teleop.experts.expert import TaskExpert

    base = TaskExpert.takeover_cue.__func__  # type: ignore[attr-defined]
    return sorted(t for t, cls in _EXPERTS.items() if cls.takeover_cue.__func__ is not base)


def expert_class(task: str) -> type[TaskExpert]:
    """The scripted expert class for ``task``; an unknown task lists the tasks that have one."""
    try:
        return _EXPERTS[task]
    except KeyError:
        raise ConfigError(f"no scripted expert for task {task!r}; have one: {expert_tasks()}") from None


def make_expert(task: str, rig, **kwargs) -> TaskExpert:
    """The scripted expert for ``task`` on ``rig``; an unknown task lists the tasks that have one."""
    return expert_class(task)(rig, **kwargs)
