"""Tasks registered by name, so that commands take ``--task stack_cup`` and new tasks plug in."""

from __future__ import annotations

from collections.abc import Callable

from robots.errors import ConfigError, UnknownTaskError
from robots.tasks.base import Task

_REGISTRY: dict[str, Callable[[], Task]] = {}


def register_task(name: str) -> Callable[[type[Task]], type[Task]]:
    """Class decorator: ``@register_task("stack_cup")``."""

    def deco(cls: type[Task]) -> type[Task]:
        if name in _REGISTRY:
            raise ConfigError(f"task {name!r} is already registered")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def task_names() -> list[str]:
    return sorted(_REGISTRY)


def make_task(name: str) -> Task:
    """A fresh task instance by name; an unknown name lists the known ones."""
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise UnknownTaskError(f"unknown task {name!r}; registered tasks: {task_names()}") from None
