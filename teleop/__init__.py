"""The teleoperation station: operator sources (gloves, trackers, the operator link, scripted experts,
replays), the live loop and recording sessions against the ``Rig`` interface.
"""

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


def __getattr__(name: str):
    """The public names, imported on first use (so importing one module does not load them all)."""
    import importlib

    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_PUBLIC[name]), name)


def __dir__() -> list[str]:
    return sorted(__all__)
