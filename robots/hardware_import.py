"""Lazy imports of the hardware libraries, so the simulated rig never needs them.

A missing library raises :class:`HardwareMissingError` that says which extra installs it, instead of a
bare ``ModuleNotFoundError`` from deep inside a driver.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from robots.errors import HardwareMissingError

HARDWARE_EXTRA = "pip install 'lima-toolkit[hardware]'"


def import_hardware(module: str, purpose: str, install: str = HARDWARE_EXTRA) -> ModuleType:
    """Import ``module`` or raise :class:`HardwareMissingError` naming ``purpose`` and how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # ModuleNotFoundError, or a wheel whose shared libraries are missing
        raise HardwareMissingError(
            f"{purpose} needs the Python module {module!r}, which could not be imported ({exc}); "
            f"install it with: {install}"
        ) from exc
