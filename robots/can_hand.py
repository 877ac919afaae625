"""A hand (or any set of joints) driven by MIT-mode CAN actuators, behind
:class:`~robots.hand_driver.HandDriver`: one motor per joint, joint = sign * motor + offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.can_mit import MitMotor, MitMotorBus
from robots.errors import ConfigError, DeviceError
from robots.hand_driver import N_HAND, HandDriver, HandFault, check_hand_vector
from robots.sharpa_wave import HAND_JOINTS


@dataclass(frozen=True)
class JointMotor:
    """How one joint maps onto its motor."""

    motor: MitMotor
    sign: float = 1.0  # +1 or -1: motor direction relative to the joint axis
    offset: float = 0.0  # joint position at motor zero, rad

    def __post_init__(self) -> None:
        if self.sign not in (1.0, -1.0):
            raise ConfigError(f"JointMotor.sign must be +1 or -1, got {self.sign}")


class CanHand(HandDriver):
    """22 joints on one CAN bus (python-can), position set points with each motor's gains."""

    def __init__(
        self, side: str, bus, joints: list[JointMotor], reply_timeout_s: float = 0.005, reply_id: int = 0
    ):
        if len(joints) != N_HAND:
            raise ConfigError(f"a CAN hand needs {N_HAND} joint motors, got {len(joints)}")
        self.side = side
        self.joints = dict(zip(HAND_JOINTS, joints, strict=True))
        self.bus = MitMotorBus(
            bus, {n: j.motor for n, j in self.joints.items()}, reply_timeout_s, reply_id=reply_id
        )
        self._raw_bus = bus

    def start(self) -> CanHand:
        self.bus.enable()
        return self

    def command(self, q: np.ndarray) -> None:
        q = check_hand_vector(q, f"{self.side} hand target")
        targets = {n: (q[i] - j.offset) * j.sign for i, (n, j) in enumerate(self.joints.items())}
        self.bus.positions(**targets)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        q, qd = np.zeros(N_HAND), np.zeros(N_HAND)
        for i, (n, j) in enumerate(self.joints.items()):
            s = self.bus.state[n]
            if s is None:
                raise DeviceError(f"{self.side} CAN hand: no state from motor {n} (id {j.motor.can_id}) yet")
            q[i], qd[i] = s.p * j.sign + j.offset, s.v * j.sign
        return q, qd

    def faults(self) -> list[HandFault]:
        out = [HandFault(code, f"driver error code {code}", n) for n, code in self.bus.fault_codes.items()]
        if self.bus.stopped_reason:
            out.append(HandFault(-1, self.bus.stopped_reason))
        return out

    def close(self) -> None:
        if self._raw_bus is not None:
            self.bus.disable()
            self._raw_bus.shutdown()
            self._raw_bus = None
