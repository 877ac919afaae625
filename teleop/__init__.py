"""The teleoperation station: operator sources (gloves, trackers, the operator link, scripted experts,
replays), the live loop and recording sessions against the ``Rig`` interface.
"""

from robots.lazy_exports import lazy_exports

_PUBLIC = {
    "OperatorSource": "teleop.sources",
    "ScriptedOperator": "teleop.sources",
    "ReplayOperator": "teleop.sources",
    "DeviceStation": "teleop.device_station",
    "TeleopLoop": "teleop.loop",
    "record_episodes": "teleop.recording",
    "EpisodeResult": "teleop.recording",
    "GloveProtocolError": "teleop.errors",
    "LinkKeyError": "teleop.errors",
    "StationError": "teleop.errors",
    "StreamFormatError": "teleop.errors",
    "TrackerLibraryMissingError": "teleop.errors",
}
__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC)
