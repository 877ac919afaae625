"""CAN-bus joint drivers speaking the MIT-mode protocol, over python-can.

One :class:`MitMotorBus` owns one CAN channel and the motors on it. Each control tick sends one command
frame per motor and collects the replies (identified by the motor id in byte 0) until all have arrived
or the reply timeout has passed; a motor that misses ``max_missed`` replies in a row is faulted.
Error frames are counted by class (Linux ``can/error.h`` bits); a bus-off error frame, or the interface
reporting ``BusState.ERROR``, latches the bus as stopped: every later command raises
:class:`~robots.errors.SafetyStopError` until :meth:`MitMotorBus.recover` clears it.
"""

from __future__ import annotations

import errno
import math
import time
from dataclasses import dataclass, field

from robots.errors import ConfigError, DeviceError, DeviceTimeoutError, SafetyStopError
from robots.mit_protocol import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    MitCommand,
    MitFrameError,
    MitRanges,
    MitState,
    in_range,
    pack_command,
    unpack_state,
)

# Error-frame classes, the bits of an error frame's arbitration id (Linux include/uapi/linux/can/error.h).
CAN_ERR_CLASSES = {
    0x001: "tx_timeout", 0x002: "lost_arbitration", 0x004: "controller", 0x008: "protocol",
    0x010: "transceiver", 0x020: "no_ack", 0x040: "bus_off", 0x080: "bus_error", 0x100: "restarted",
}  # fmt: skip
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100


@dataclass(frozen=True)
class MitMotor:
    """One actuator on the bus."""

    can_id: int  # the motor's CAN id (commands go to it; its replies carry it in byte 0, so 1..255)
    ranges: MitRanges = field(default_factory=MitRanges)  # the firmware's value ranges
    kp: float = 5.0  # default position gain, N m/rad
    kd: float = 0.2  # default velocity gain, N m s/rad

    def __post_init__(self) -> None:
        if not 0 < self.can_id <= 0xFF:
            raise ConfigError(
                f"MitMotor.can_id must be in 1..255 (a reply names its motor in one byte), got {self.can_id}"
            )
        if not (0 <= self.kp <= self.ranges.kp_max and 0 <= self.kd <= self.ranges.kd_max):
            raise ConfigError(f"MitMotor gains kp={self.kp}, kd={self.kd} outside the firmware ranges")


@dataclass
class BusCounters:
    """What happened on the bus; every anomaly is counted, none is silent."""

    sent: int = 0
    replies: int = 0
    timeouts: int = 0  # replies that did not arrive in time
    send_errors: int = 0
    bad_frames: int = 0  # replies that did not decode
    saturated: int = 0  # commands with a field outside the firmware ranges (sent saturated)
    error_frames: dict[str, int] = field(default_factory=dict)  # class -> count
    bus_off: int = 0
    tx_full: int = 0  # sends the interface refused for a full transmit queue (ENOBUFS), then retried
    foreign: int = 0  # frames on the bus that were not a reply to us (another arbitration id)


class MitMotorBus:
    """MIT-mode motors on one python-can bus."""

    def __init__(
        self,
        bus,  # a python-can BusABC (socketcan, pcan, virtual, ...)
        motors: dict[str, MitMotor],
        reply_timeout_s: float = 0.005,
        max_missed: int = 3,
        reply_id: int = 0,
        tx_retry_s: float = 0.0005,
    ):
        if not motors:
            raise ConfigError("MitMotorBus needs at least one motor")
        ids = [m.can_id for m in motors.values()]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"motor CAN ids must be unique, got {sorted(ids)}")
        if not reply_timeout_s > 0:
            raise ConfigError(f"reply_timeout_s must be > 0, got {reply_timeout_s}")
        self.bus = bus
        self.motors = dict(motors)
        self._by_id = {m.can_id: name for name, m in motors.items()}
        self.reply_timeout_s = reply_timeout_s
        self.max_missed = max_missed
        # the arbitration id the drivers answer on (MIT firmware: the master id, 0 unless configured);
        # a frame on another id is someone else's, even when its byte 0 looks like one of our motors
        self.reply_id = reply_id
        # SocketCAN queues 10 frames by default (txqueuelen) and refuses more with ENOBUFS; 22 set
        # points back to back overflow it, so a full queue is waited out in steps of this long
        self.tx_retry_s = tx_retry_s
        self.counters = BusCounters()
        self.state: dict[str, MitState | None] = dict.fromkeys(motors)
        self.state_t_ns: dict[str, int] = dict.fromkeys(motors, 0)
        self.missed: dict[str, int] = dict.fromkeys(motors, 0)
        self.fault_codes: dict[str, int] = {}  # motor -> non-zero driver error code of its latest reply
        self.stopped_reason: str | None = None

    # --- control ---------------------------------------------------------------------------------
    def enable(self) -> dict[str, MitState]:
        """Enter motor mode on every motor; raise :class:`DeviceTimeoutError` naming any that is silent."""
        replies = self._exchange({n: ENTER_MOTOR_MODE for n in self.motors})
        missing = [n for n, s in replies.items() if s is None]
        if missing:
            raise DeviceTimeoutError(
                f"CAN motors {missing} (ids {[self.motors[n].can_id for n in missing]}) did not answer the "
                f"enter-motor-mode frame within {self.reply_timeout_s * 1e3:.1f} ms"
            )
        return replies  # type: ignore[return-value]

    def disable(self) -> None:
        """Exit motor mode (the drivers go limp); best effort, never raises on a dead bus."""
        for m in self.motors.values():
            self._send(m.can_id, EXIT_MOTOR_MODE, raise_on_error=False)

    def command(self, commands: dict[str, MitCommand]) -> dict[str, MitState | None]:
        """Send one set point per named motor and collect the replies (None where a reply timed out)."""
        self._check_running()
        frames = {}
        for name, cmd in commands.items():
            motor = self._motor(name)
            if not in_range(cmd, motor.ranges):
                self.counters.saturated += 1
            frames[name] = pack_command(cmd, motor.ranges)
        replies = self._exchange(frames)
        faulted = [n for n in replies if self.missed[n] >= self.max_missed]
        if faulted:
            raise DeviceTimeoutError(
                f"CAN motors {faulted} missed {self.max_missed} replies in a row "
                f"(timeout {self.reply_timeout_s * 1e3:.1f} ms): check power and wiring"
            )
        return replies

    def positions(self, kp: float | None = None, kd: float | None = None, **targets: float) -> dict:
        """Convenience: position set points with each motor's default gains."""
        cmds = {}
        for name, p in targets.items():
            m = self._motor(name)
            cmds[name] = MitCommand(p, 0.0, m.kp if kp is None else kp, m.kd if kd is None else kd, 0.0)
        return self.command(cmds)

    def recover(self) -> None:
        """Clear a latched bus-off after the interface has restarted (the operator's decision)."""
        self.stopped_reason = None
        self.missed = dict.fromkeys(self.motors, 0)

    # --- internals -------------------------------------------------------------------------------
    def _motor(self, name: str) -> MitMotor:
        try:
            return self.motors[name]
        except KeyError:
            raise ConfigError(f"unknown CAN motor {name!r}; this bus has {sorted(self.motors)}") from None

    def _check_running(self) -> None:
        self._poll_bus_state()
        if self.stopped_reason is not None:
            raise SafetyStopError(f"CAN bus {self._channel()} stopped: {self.stopped_reason}; call recover()")

    def _channel(self) -> str:
        return str(getattr(self.bus, "channel_info", "") or getattr(self.bus, "channel", "?"))

    def _poll_bus_state(self) -> None:
        import can

        try:
            state = self.bus.state
        except NotImplementedError:
            return
        if state == can.BusState.ERROR and self.stopped_reason is None:
            self.counters.bus_off += 1
            self.stopped_reason = "the interface reports bus-off (BusState.ERROR)"

    def _send(self, can_id: int, data: bytes, raise_on_error: bool = True) -> bool:
        import can

        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            try:
                self.bus.send(msg, timeout=self.reply_timeout_s)
                break
            except can.CanError as exc:
                if _queue_full(exc) and time.monotonic() < deadline:  # the queue drains at the bit rate
                    self.counters.tx_full += 1
                    time.sleep(self.tx_retry_s)
                    continue
                self.counters.send_errors += 1
                if raise_on_error:
                    raise DeviceError(
                        f"CAN send to id {can_id:#x} on {self._channel()} failed: {exc}"
                    ) from exc
                return False
        self.counters.sent += 1
        return True

    def _exchange(self, frames: dict[str, bytes]) -> dict[str, MitState | None]:
        for name, data in frames.items():
            self._send(self.motors[name].can_id, data)
        waiting = set(frames)
        replies: dict[str, MitState | None] = dict.fromkeys(frames)
        deadline = time.monotonic() + self.reply_timeout_s
        while waiting:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            msg = self.bus.recv(timeout=left)
            if msg is None:
                break
            self._take(msg, waiting, replies)
        for name in waiting:
            self.counters.timeouts += 1
            self.missed[name] += 1
        return replies

    def _take(self, msg, waiting: set[str], replies: dict[str, MitState | None]) -> None:
        if msg.is_error_frame:
            self._on_error_frame(msg.arbitration_id)
            return
        if msg.is_remote_frame or len(msg.data) < 1:
            return
        if msg.arbitration_id != self.reply_id or msg.is_extended_id:
            self.counters.foreign += 1
            return
        name = self._by_id.get(msg.data[0])
        if name is None:
            return  # traffic of another node
        try:
            s = unpack_state(bytes(msg.data), self.motors[name].ranges)
        except MitFrameError:
            self.counters.bad_frames += 1
            return
        self.counters.replies += 1
        self.state[name], self.state_t_ns[name] = s, time.monotonic_ns()
        self.missed[name] = 0
        if s.error_code:
            self.fault_codes[name] = s.error_code
        else:
            self.fault_codes.pop(name, None)
        if name in waiting:
            waiting.discard(name)
            replies[name] = s

    def _on_error_frame(self, err_id: int) -> None:
        for bit, cls in CAN_ERR_CLASSES.items():
            if err_id & bit:
                self.counters.error_frames[cls] = self.counters.error_frames.get(cls, 0) + 1
        if err_id & CAN_ERR_BUSOFF:
            self.counters.bus_off += 1
            self.stopped_reason = "a bus-off error frame was received"


def _queue_full(exc: Exception) -> bool:
    """Whether a python-can send error is the interface's full transmit queue (ENOBUFS)."""
    code = getattr(exc, "error_code", None)
    return code == errno.ENOBUFS or "No buffer space" in str(exc)


def mit_torque(cmd: MitCommand, p: float, v: float) -> float:
    """The torque an MIT-mode driver applies for ``cmd`` at position ``p``, velocity ``v``."""
    t = cmd.kp * (cmd.p - p) + cmd.kd * (cmd.v - v) + cmd.t_ff
    return t if math.isfinite(t) else 0.0
