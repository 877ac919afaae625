"""Experts registered by task name, so that ``--operator scripted`` finds the one for ``--task``."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from robots.errors import ConfigError

if TYPE_CHECKING:
    from teleop.experts.expert import TaskExpert

_EXPERTS: dict[str, Callable[..., TaskExpert]] = {}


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


def make_expert(task: str, rig, **kwargs) -> TaskExpert:
    """The scripted expert for ``task`` on ``rig``; an unknown task lists the tasks that have one."""
    try:
        cls = _EXPERTS[task]
    except KeyError:
        raise ConfigError(f"no scripted expert for task {task!r}; have one: {expert_tasks()}") from None
    return cls(rig, **kwargs)
