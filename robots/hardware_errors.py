"""Exceptions of the real rig's drivers: each names the device and what went wrong."""

from __future__ import annotations


class HardwareMissingError(ImportError):
    """A hardware library (ur-rtde, pyrealsense2, the vendor's hand SDK) is not installed."""


class DeviceError(RuntimeError):
    """A device did not answer, answered garbage, or reported a fault."""


class DeviceTimeoutError(DeviceError):
    """A device did not answer within its timeout."""


class SafetyStopError(DeviceError):
    """The rig is stopped (protective or emergency stop, deadman, link watchdog, bus-off).

    Commands are refused until the cause is cleared and the rig is re-armed."""
