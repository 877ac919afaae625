"""The toolkit's exception root and the robots package's exceptions.

Every package's errors subclass :class:`LimaError` (as mink's subclass ``MinkError``), so a command-line
entry point catches that one class and prints the message. The root lives here because ``robots`` is
the leaf of the import graph: every package may import it. Each error also keeps the built-in class it
was (``ValueError``, ``RuntimeError``, ...) as a second base, so code that catches those still does.
Each message says what was wrong, with the offending value or device.
"""

from __future__ import annotations

__all__ = [
    "ClosedError",
    "CommandError",
    "ConfigError",
    "DescriptionError",
    "DeviceError",
    "DeviceTimeoutError",
    "HandFaultError",
    "HardwareMissingError",
    "LimaError",
    "MitFrameError",
    "RenderError",
    "SafetyStopError",
    "TaskSetupError",
    "UnknownTaskError",
]


class LimaError(Exception):
    """The root of every error the toolkit raises on purpose."""


class ConfigError(LimaError, ValueError):
    """A configuration or argument value that is out of range or inconsistent; names the field."""


class DescriptionError(LimaError, ValueError):
    """A robot description (URDF, official model path, rig layout) is missing or malformed."""


class CommandError(LimaError, ValueError):
    """A rig command is malformed: wrong shape, non-finite values, or an unknown joint."""


class UnknownTaskError(LimaError, KeyError):
    """A task name that is not registered."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else "unknown task"


class HardwareMissingError(LimaError, ImportError):
    """A hardware library (ur-rtde, pyrealsense2, the vendor's hand SDK) is not installed."""


class DeviceError(LimaError, RuntimeError):
    """A device did not answer, answered garbage, or reported a fault."""


class DeviceTimeoutError(DeviceError):
    """A device did not answer within its timeout."""


class SafetyStopError(DeviceError):
    """The rig is stopped (protective or emergency stop, deadman, link watchdog, bus-off).

    Commands are refused until the cause is cleared and the rig is re-armed."""


class HandFaultError(DeviceError):
    """The hand reports faults; they are listed, with the SDK's descriptions."""

    def __init__(self, side: str, faults: list):  # robots.hand_driver.HandFault items
        self.side, self.faults = side, faults
        listed = "; ".join(f"{f.code}: {f.message}" for f in faults)
        super().__init__(f"{side} SharpaWave hand reports faults: {listed}")


class MitFrameError(LimaError, ValueError):
    """A frame that is not a valid MIT-mode command or reply."""


class ClosedError(LimaError, RuntimeError):
    """A rig or renderer used after ``close()``."""


class RenderError(LimaError, RuntimeError):
    """Offscreen rendering cannot start: the ``MUJOCO_GL`` backend is unsupported or missing."""


class TaskSetupError(LimaError, RuntimeError):
    """A simulated task cannot set its scene up or plan its script (no room for the objects, a
    keyframe out of reach)."""
