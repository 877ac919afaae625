"""A package's public names, imported on first use (PEP 562): ``import lima`` stays cheap, and
``lima.Policy`` or ``from lima import Policy`` still work. Every package's ``__init__`` uses it."""

from __future__ import annotations

import importlib
from collections.abc import Callable

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, public: dict[str, str]
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """(``__getattr__``, ``__dir__``) for ``package`` whose public names live in the modules ``public``
    maps them to."""

    def __getattr__(name: str) -> object:
        if name not in public:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(public[name]), name)

    def __dir__() -> list[str]:
        return sorted(public)

    return __getattr__, __dir__
