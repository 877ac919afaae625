"""A simulated MIT-mode actuator node: a peer on a real python-can bus (``virtual`` here, any interface).

It answers like a driver running the mini-cheetah firmware: motor mode on/off, set-zero, and for each
command the PD + feed-forward torque drives a rigid inertia with viscous friction, integrated over the
time since the previous command; the reply carries the new state. Faults can be injected to test the
host side: dropped replies, a reply delay, driver error codes and error frames (bus-off among them).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

from robots.can_mit import mit_torque
from robots.mit_protocol import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    MitCommand,
    MitFrameError,
    MitRanges,
    MitState,
    pack_state,
    unpack_command,
)


@dataclass
class SimMotor:
    """The physical state of one simulated actuator."""

    can_id: int
    ranges: MitRanges
    inertia: float = 1e-3  # kg m^2 at the output
    damping: float = 0.01  # N m s/rad
    p: float = 0.0
    v: float = 0.0
    t: float = 0.0
    enabled: bool = False
    last_s: float | None = None
    error_code: int = 0  # reported in byte 7 of 8-byte replies


def _backward_euler_step(m: SimMotor, cmd: MitCommand, h: float) -> None:
    """One step of ``I v' = tau - c v``, ``p' = v`` with the PD + feed-forward torque taken at the step's
    end (backward Euler): stable at any step for stiff gains, so a step costs the same whatever the time
    between commands. Forward steps would need 0.2 ms ones, up to 5 500 a 22-motor exchange, and that
    Python work shares the cores of the driver it answers. Where the torque saturates, it is held at the
    limit over the step instead."""
    # tau(p1, v1) = kp (p_des - p1) + kd (v_des - v1) + t_ff, with p1 = p + h v1: solve for v1
    drive = cmd.kp * (cmd.p - m.p) + cmd.kd * cmd.v + cmd.t_ff
    v1 = (m.v + h * drive / m.inertia) / (1.0 + h * (cmd.kd + m.damping + h * cmd.kp) / m.inertia)
    tau = mit_torque(cmd, m.p + h * v1, v1)
    if abs(tau) > m.ranges.t_max:
        tau = math.copysign(m.ranges.t_max, tau)
        v1 = (m.v + h * tau / m.inertia) / (1.0 + h * m.damping / m.inertia)
    m.v, m.p, m.t = v1, m.p + h * v1, tau


class MitActuatorNode:
    """One or more simulated motors answering on ``bus`` from a background thread."""

    def __init__(self, bus, motors: dict[int, MitRanges], eight_byte_replies: bool = True):
        self.bus = bus
        self.motors = {i: SimMotor(i, r) for i, r in motors.items()}
        self.eight_byte = eight_byte_replies
        self.drop_replies: set[int] = set()  # ids that stay silent
        self.reply_delay_s = 0.0
        self.frames_seen = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="MitActuatorNode", daemon=True)

    def start(self) -> MitActuatorNode:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

    def send_error_frame(self, err_class_bits: int) -> None:
        """Put an error frame on the bus, as a CAN controller reports bus errors."""
        import can

        self.bus.send(can.Message(arbitration_id=err_class_bits, is_error_frame=True, is_extended_id=False))

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.02)
            if msg is None or msg.is_error_frame or msg.arbitration_id not in self.motors:
                continue
            self.frames_seen += 1
            m = self.motors[msg.arbitration_id]
            reply = self._handle(m, bytes(msg.data))
            if reply is None or m.can_id in self.drop_replies:
                continue
            if self.reply_delay_s:
                time.sleep(self.reply_delay_s)
            import can

            self.bus.send(can.Message(arbitration_id=0, data=reply, is_extended_id=False))

    def _handle(self, m: SimMotor, data: bytes) -> bytes | None:
        now = time.monotonic()
        if data == ENTER_MOTOR_MODE:
            m.enabled, m.last_s = True, now
        elif data == EXIT_MOTOR_MODE:
            m.enabled, m.v, m.t = False, 0.0, 0.0
        elif data == SET_ZERO:
            m.p = 0.0
        else:
            try:
                cmd = unpack_command(data, m.ranges)
            except MitFrameError:
                return None
            if m.enabled:
                dt = min(now - (m.last_s or now), 0.05)
                m.last_s = now
                n = max(1, math.ceil(dt / 5e-3))
                for _ in range(n):
                    _backward_euler_step(m, cmd, dt / n)
        temp, err = (30.0, m.error_code) if self.eight_byte else (None, None)
        return pack_state(MitState(m.can_id, m.p, m.v, m.t, temp, err), m.ranges)
