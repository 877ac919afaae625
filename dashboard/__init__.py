"""The viser dashboard: a UI over the libraries (the rig, operator frames, cameras, plots, recording
controls, the episode browser and policy rollouts).
"""

from robots.lazy_exports import lazy_exports

_PUBLIC = {
    "DashboardConfig": "dashboard.config",
    "Dashboard": "dashboard.server",
}
__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC)
