"""How the dashboard serves: address, update rates, plot window."""

from __future__ import annotations

import math
from dataclasses import dataclass

from robots.errors import ConfigError

LOOPBACK = ("127.0.0.1", "localhost", "::1")


@dataclass(frozen=True)
class DashboardConfig:
    host: str = "127.0.0.1"  # address viser binds; anything but loopback exposes the rig to the network
    port: int = 8080  # HTTP + websocket port
    scene_hz: float = 30.0  # most 3D-pose updates sent to the browsers per second
    image_hz: float = 10.0  # most camera-image updates per second (JPEG encoding costs CPU)
    text_hz: float = 4.0  # diagnostics, rates and recording status refreshes per second
    plot_window_s: float = 10.0  # seconds of history in the live joint plots
    jpeg_quality: int = 80  # quality of the camera images sent to the browser
    loop_hz: float = 30.0  # the control loop's nominal rate (the rate governor compares against it)
    adaptive: bool = True  # slow the scene and image updates while the loop falls behind
    thread_nice: int = 0  # niceness of the dashboard's threads (see server.py on why not lower)

    def __post_init__(self) -> None:
        if not self.host:
            raise ConfigError("host must be a non-empty address, got ''")
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"port must be in [0, 65535], got {self.port}")
        for name in ("scene_hz", "image_hz", "text_hz", "plot_window_s", "loop_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a positive number, got {v}")
        if not 0 <= self.thread_nice <= 19:
            raise ConfigError(f"thread_nice must be in [0, 19], got {self.thread_nice}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality must be in [1, 100], got {self.jpeg_quality}")

    @property
    def exposed(self) -> bool:
        """True when the dashboard is reachable from other machines."""
        return self.host not in LOOPBACK

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{host}:{self.port}"


def exposure_warning(config: DashboardConfig) -> str | None:
    """The warning printed when ``--host`` makes the dashboard reachable from the network."""
    if not config.exposed:
        return None
    return (
        f"warning: the dashboard binds {config.host}: anyone who can reach this machine on port "
        f"{config.port} can watch the cameras and start or stop recordings and rollouts"
    )
