"""The operator PC's side of the station link: read the live station (SteamVR trackers + Manus gloves)
or a scripted operator, and stream signed operator frames and heartbeats to the rig host.

    lima-teleop link-send --to RIG_HOST:14600 --key-file operator_link.key [--operator live|scripted]
"""

from __future__ import annotations

import threading
import time

from robots.errors import ConfigError
from teleop.sources import OperatorSource
from teleop.station_link import StationLinkSender


def stream(source: OperatorSource, sender: StationLinkSender, rate_hz: float = 120.0,
           heartbeat_hz: float = 10.0, duration_s: float | None = None,
           stop: threading.Event | None = None) -> int:  # fmt: skip
    """Send the latest frame at ``rate_hz`` and heartbeats at ``heartbeat_hz`` until ``duration_s`` has
    passed or ``stop`` is set (whichever comes first; neither: forever); return frames sent."""
    if rate_hz <= 0 or heartbeat_hz <= 0:
        raise ConfigError(f"rates must be > 0 Hz, got {rate_hz} and {heartbeat_hz}")
    period, hb_period = 1.0 / rate_hz, 1.0 / heartbeat_hz
    t0 = next_frame = next_beat = time.monotonic()
    n = 0
    while (duration_s is None or time.monotonic() - t0 < duration_s) and not (stop and stop.is_set()):
        now = time.monotonic()
        if now >= next_beat:
            sender.send_heartbeat()
            next_beat += hb_period
        if now >= next_frame:
            sender.send_frame(source.latest(time.monotonic_ns()))
            n += 1
            next_frame += period
        pause = max(0.0, min(next_frame, next_beat) - time.monotonic())
        if stop is None:
            time.sleep(pause)
        else:
            stop.wait(pause)
    return n
