"""The viser dashboard: a UI over the libraries (the rig, operator frames, cameras, plots, recording
controls, the episode browser and policy rollouts).
"""

_PUBLIC = {
    "DashboardConfig": "dashboard.config",
    "Dashboard": "dashboard.server",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    """The public names, imported on first use (so importing one module does not load them all)."""
    import importlib

    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_PUBLIC[name]), name)


def __dir__() -> list[str]:
    return sorted(__all__)
