"""The operator link as the teleop loop's operator source on the real rig: a receiver configured from the
rig file's ``link`` section whose watchdog holds, resumes and stops the rig."""

from __future__ import annotations

from pathlib import Path

from robots.errors import ConfigError
from robots.rig_file import load_rig_file
from teleop.station_link import StationLinkReceiver, load_key


def link_receiver_from_rig_file(rig_file: str | Path, rig) -> StationLinkReceiver:
    """A receiver for the rig file's link, wired to the rig's hold / resume / stop where it has them."""
    rf = load_rig_file(rig_file)
    if rf.link is None:
        raise ConfigError(f"rig file {rig_file} has no 'link' section; --operator link needs one")
    key = load_key(rf.resolve(rf.link.key_file))
    return StationLinkReceiver(
        key, rf.link.host, rf.link.port, rf.link.hold_after_s, rf.link.stop_after_s,
        on_hold=lambda reason: rig.hold(reason, by="link"), on_stop=rig.stop,
        on_resume=lambda: rig.resume(by="link"),
    )  # fmt: skip
