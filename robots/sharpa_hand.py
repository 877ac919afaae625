"""SharpaWave hands through the vendor's Python SDK, behind :class:`~robots.hand_driver.HandDriver`.

The SDK is not public, so this module fixes the thin boundary it expects; a lab whose SDK spells
things differently writes a small adapter module with these names and points the rig file's
``sdk_module`` at it. The module must provide::

    connect(serial: str, side: str) -> device        # opens one hand
    device.set_control_mode("position")
    device.set_joint_positions(q: list[float])       # 22 rad, SharpaWave controller order
    device.get_joint_positions() -> list[float]      # 22 rad
    device.get_joint_velocities() -> list[float]     # 22 rad/s
    device.get_fault_codes() -> list[int]            # empty when healthy
    device.describe_fault(code: int) -> str
    device.clear_faults() -> None
    device.close() -> None

The SDK is imported lazily, on :meth:`SharpaSdkHand.start`, with a message naming what to install.
"""

from __future__ import annotations

import numpy as np

from robots.errors import DeviceError, HandFaultError
from robots.hand_driver import HandDriver, HandFault, check_hand_vector
from robots.hardware_import import import_hardware

DEFAULT_SDK_MODULE = "sharpa_wave_sdk"
SDK_INSTALL = "the SharpaWave Python SDK from the vendor (or an adapter module named in the rig file)"


class SharpaSdkHand(HandDriver):
    """One SharpaWave hand in position mode."""

    def __init__(self, side: str, serial: str, sdk_module: str = DEFAULT_SDK_MODULE, sdk=None):
        self.side, self.serial, self.sdk_module = side, serial, sdk_module
        self._sdk = sdk  # the module (tests pass a fake at the same boundary)
        self.device = None
        self.commands_refused = 0  # targets not sent because the hand was faulted

    def start(self) -> SharpaSdkHand:
        sdk = self._sdk or import_hardware(self.sdk_module, f"the {self.side} SharpaWave hand", SDK_INSTALL)
        try:
            self.device = sdk.connect(self.serial, self.side)
        except Exception as exc:  # the SDK's own exception types are unknown here
            raise DeviceError(f"cannot open the {self.side} SharpaWave hand {self.serial!r}: {exc}") from exc
        self.device.set_control_mode("position")
        present = self.faults()
        if present:
            raise HandFaultError(self.side, present)
        return self

    def command(self, q: np.ndarray) -> None:
        q = check_hand_vector(q, f"{self.side} hand target")
        present = self.faults()
        if present:
            self.commands_refused += 1
            raise HandFaultError(self.side, present)
        self.device.set_joint_positions([float(x) for x in q])

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        q = check_hand_vector(self.device.get_joint_positions(), f"{self.side} hand positions from the SDK")
        qd = check_hand_vector(
            self.device.get_joint_velocities(), f"{self.side} hand velocities from the SDK"
        )
        return q, qd

    def faults(self) -> list[HandFault]:
        return [
            HandFault(int(c), str(self.device.describe_fault(int(c)))) for c in self.device.get_fault_codes()
        ]

    def clear_faults(self) -> None:
        self.device.clear_faults()

    def close(self) -> None:
        if self.device is not None:
            self.device.close()
            self.device = None
