"""Stand-ins for what cannot exist on a test machine, faked at the libraries' documented Python API:
the UR controller behind ur-rtde's RTDEControlInterface / RTDEReceiveInterface, and the SharpaWave SDK
boundary of robots/sharpa_hand.py. They record every call with a time stamp so tests check the sequence.
"""

from __future__ import annotations

import datetime
import threading
import time

import numpy as np

# RTDE safety_status_bits, as the controller reports them (bit 0: normal mode)
SAFETY_BITS = {"reduced_mode": 1, "protective_stop": 2, "safeguard_stop": 4, "emergency_stop": 7,
               "violation": 8, "fault": 9}  # fmt: skip


class FakeUrController:
    """One UR controller: the robot tracks servoJ set points exactly; safety flags are set by the test.

    As strict as the real one where ur-rtde is: servoJ's parameters are range-checked (ValueError),
    servoJ returns False while the control script is not running (stopped by a safety event, by the
    watchdog, or never started), and an armed watchdog that is not kicked within 1/min_frequency stops
    the script, as the controller does when its host hangs."""

    def __init__(self, q0):
        self.q = np.asarray(q0, float).copy()
        self.qd = np.zeros(6)
        self.calls: list[tuple[int, str, tuple]] = []  # (monotonic ns, method, args)
        self.protective_stop = False
        self.emergency_stop = False
        self.safeguard_stop = False
        self.reduced_mode = False
        self.violation = False
        self.fault = False
        self.connected = True
        self.script_running = True
        self.watchdog_hz: float | None = None  # armed by setWatchdog
        self.last_kick = time.monotonic()
        self.watchdog_tripped = False
        self.hang = threading.Event()  # set: waitPeriod blocks, as a host that hangs mid-loop
        self.servoj_error: Exception | None = None  # raised once by the next servoJ (a driver fault)
        self.stop_threads: list[str] = []  # the thread each servoStop came from
        self.lock = threading.Lock()

    def safety_bits(self) -> int:
        bits = 0
        for name, bit in SAFETY_BITS.items():
            if getattr(self, name):
                bits |= 1 << bit
        return bits or 1  # normal mode

    def program_running(self) -> bool:
        """The control script runs unless a stop ended it or the watchdog went unkicked."""
        with self.lock:
            if (self.script_running and self.watchdog_hz is not None
                    and time.monotonic() - self.last_kick > 1.0 / self.watchdog_hz):  # fmt: skip
                self.script_running, self.watchdog_tripped = False, True
            if self.safety_bits() & ~(1 | 1 << SAFETY_BITS["reduced_mode"]):  # a stop ends the script
                self.script_running = False
            return self.script_running

    def record(self, name: str, *args) -> None:
        with self.lock:
            self.calls.append((time.monotonic_ns(), name, args))

    def named(self, name: str) -> list[tuple[int, str, tuple]]:
        with self.lock:
            return [c for c in self.calls if c[1] == name]


class FakeRTDEControl:
    """rtde_control.RTDEControlInterface(hostname, frequency=-1.0, flags, ur_cap_port, rt_priority)."""

    def __init__(self, hostname: str, frequency: float = -1.0, flags: int = 1, ur_cap_port: int = 50002,
                 rt_priority: int = 0, *, controller: FakeUrController):  # fmt: skip
        self.c, self.frequency = controller, frequency
        self.c.record("RTDEControlInterface", hostname, frequency)

    def initPeriod(self) -> datetime.timedelta:
        return datetime.timedelta(microseconds=time.monotonic_ns() // 1000)

    def waitPeriod(self, arg0: datetime.timedelta) -> None:
        while self.c.hang.is_set():  # the host hangs here (a test releases it)
            time.sleep(0.01)
        end = arg0.total_seconds() + 1.0 / self.frequency
        left = end - time.monotonic()
        if left > 0:
            time.sleep(left)

    def servoJ(self, arg0, arg1, arg2, arg3, arg4, arg5) -> bool:
        # ur-rtde's own checks (verifyValueIsWithin raises std::range_error: ValueError in Python)
        ranges = (("speed", arg1, 0.0, 3.14), ("acceleration", arg2, 0.0, 40.0),
                  ("lookahead_time", arg4, 0.03, 0.2), ("gain", arg5, 100.0, 2000.0))  # fmt: skip
        for name, v, lo, hi in ranges:
            if not lo <= v <= hi:
                raise ValueError(f"{name} is not within the range [{lo}, {hi}]: {v}")
        if len(arg0) != 6:
            raise ValueError(f"servoJ needs 6 joint positions, got {len(arg0)}")
        if self.c.servoj_error is not None:
            err, self.c.servoj_error = self.c.servoj_error, None
            raise err
        self.c.record("servoJ", list(arg0), arg1, arg2, arg3, arg4, arg5)
        if not self.c.program_running():
            return False
        with self.c.lock:
            self.c.q = np.asarray(arg0, float)
        return True

    def servoStop(self, a: float = 10.0) -> bool:
        self.c.record("servoStop", a)
        self.c.stop_threads.append(threading.current_thread().name)
        return self.c.program_running()

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self.c.record("setWatchdog", min_frequency)
        with self.c.lock:
            self.c.watchdog_hz, self.c.last_kick = float(min_frequency), time.monotonic()
        return self.c.program_running()

    def kickWatchdog(self) -> bool:
        if not self.c.program_running():
            return False
        with self.c.lock:
            self.c.last_kick = time.monotonic()
        return True

    def isConnected(self) -> bool:
        return self.c.connected

    def isProgramRunning(self) -> bool:
        return self.c.program_running()

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        self.c.record("stopJ", a, asynchronous)

    def stopScript(self) -> None:
        self.c.record("stopScript")

    def reuploadScript(self) -> bool:
        self.c.record("reuploadScript")
        if self.c.safety_bits() != 1:
            return False
        with self.c.lock:
            self.c.script_running, self.c.watchdog_hz, self.c.watchdog_tripped = True, None, False
        return True

    def disconnect(self) -> None:
        self.c.record("control.disconnect")


class FakeRTDEReceive:
    """rtde_receive.RTDEReceiveInterface(hostname, frequency=-1.0, variables=[], verbose=False, ...)."""

    def __init__(self, hostname: str, frequency: float = -1.0, variables=(), verbose: bool = False,
                 use_upper_range_registers: bool = False, rt_priority: int = 0, *,
                 controller: FakeUrController):  # fmt: skip
        self.c = controller
        self.t0 = time.monotonic()

    def getActualQ(self) -> list[float]:
        with self.c.lock:
            return self.c.q.tolist()

    def getActualQd(self) -> list[float]:
        return self.c.qd.tolist()

    def getTimestamp(self) -> float:
        return time.monotonic() - self.t0

    def isProtectiveStopped(self) -> bool:
        return self.c.protective_stop

    def isEmergencyStopped(self) -> bool:
        return self.c.emergency_stop

    def getSafetyMode(self) -> int:
        c = self.c  # UR safety-mode codes: 1 normal, 2 reduced, 3 protective, 5 safeguard, 7 system e-stop
        return 7 if c.emergency_stop else 3 if c.protective_stop else 5 if c.safeguard_stop else (
            2 if c.reduced_mode else 1)  # fmt: skip

    def getSafetyStatusBits(self) -> int:
        return self.c.safety_bits()

    def getRuntimeState(self) -> int:
        return 2 if self.c.program_running() else 1  # PLAYING / STOPPED

    def isConnected(self) -> bool:
        return self.c.connected

    def disconnect(self) -> None:
        self.c.record("receive.disconnect")


def rtde_factory(controllers: dict[str, FakeUrController]):
    """A RigBackends.rtde replacement: ip -> the fake controller at that address."""

    def connect(ip: str, hz: float):
        c = controllers[ip]
        return FakeRTDEControl(ip, hz, controller=c), FakeRTDEReceive(ip, hz, controller=c)

    return connect


class FakeSharpaDevice:
    def __init__(self, serial: str, side: str):
        self.serial, self.side = serial, side
        self.mode: str | None = None
        self.q = np.zeros(22)
        self.fault_codes: list[int] = []
        self.sent: list[list[float]] = []
        self.closed = False

    def set_control_mode(self, mode: str) -> None:
        self.mode = mode

    def set_joint_positions(self, q) -> None:
        assert self.mode == "position", "positions sent before position mode"
        assert len(q) == 22
        self.sent.append(list(q))
        self.q = np.asarray(q, float)

    def get_joint_positions(self) -> list[float]:
        return self.q.tolist()

    def get_joint_velocities(self) -> list[float]:
        return [0.0] * 22

    def get_fault_codes(self) -> list[int]:
        return list(self.fault_codes)

    def describe_fault(self, code: int) -> str:
        return {0x21: "over-temperature", 0x42: "encoder lost"}.get(code, "unknown fault")

    def clear_faults(self) -> None:
        self.fault_codes.clear()

    def close(self) -> None:
        self.closed = True


class FakeSharpaSdk:
    """The module-level boundary: connect(serial, side) -> device."""

    def __init__(self):
        self.devices: dict[str, FakeSharpaDevice] = {}

    def connect(self, serial: str, side: str) -> FakeSharpaDevice:
        self.devices[side] = FakeSharpaDevice(serial, side)
        return self.devices[side]


class BoundedTxBus:
    """A python-can bus with SocketCAN's transmit queue: ``txqueuelen`` frames (the kernel's default is
    10) drain at the bit rate, and a send into a full queue raises ``CanOperationError`` with errno
    ENOBUFS, as python-can's socketcan interface does. Receiving passes through."""

    FRAME_BITS = 130  # an 8-byte standard frame with its stuff bits and inter-frame space

    def __init__(self, inner, txqueuelen: int = 10, bitrate: int = 1_000_000):
        import collections

        self.inner, self.txqueuelen = inner, txqueuelen
        self.frame_s = self.FRAME_BITS / bitrate
        self._done: collections.deque[float] = collections.deque()  # when each queued frame is on the wire
        self.refused = 0

    def send(self, msg, timeout=None) -> None:
        import errno

        import can

        now = time.monotonic()
        while self._done and self._done[0] <= now:
            self._done.popleft()
        if len(self._done) >= self.txqueuelen:
            self.refused += 1
            raise can.CanOperationError(
                f"Failed to transmit: [Errno {errno.ENOBUFS}] No buffer space available", errno.ENOBUFS
            )
        self._done.append(max(now, self._done[-1] if self._done else now) + self.frame_s)
        self.inner.send(msg, timeout)

    def recv(self, timeout=None):
        return self.inner.recv(timeout)

    def __getattr__(self, name):
        return getattr(self.inner, name)
