"""Stand-ins for what cannot exist on a test machine, faked at the libraries' documented Python API:
the UR controller behind ur-rtde's RTDEControlInterface / RTDEReceiveInterface, and the SharpaWave SDK
boundary of robots/sharpa_hand.py. They record every call with a time stamp so tests check the sequence.
"""

from __future__ import annotations

import datetime
import threading
import time

import numpy as np


class FakeUrController:
    """One UR controller: the robot tracks servoJ set points exactly; safety flags are set by the test."""

    def __init__(self, q0):
        self.q = np.asarray(q0, float).copy()
        self.qd = np.zeros(6)
        self.calls: list[tuple[int, str, tuple]] = []  # (monotonic ns, method, args)
        self.protective_stop = False
        self.emergency_stop = False
        self.lock = threading.Lock()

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
        end = arg0.total_seconds() + 1.0 / self.frequency
        left = end - time.monotonic()
        if left > 0:
            time.sleep(left)

    def servoJ(self, arg0, arg1, arg2, arg3, arg4, arg5) -> bool:
        self.c.record("servoJ", list(arg0), arg1, arg2, arg3, arg4, arg5)
        if self.c.protective_stop or self.c.emergency_stop:
            return False
        with self.c.lock:
            self.c.q = np.asarray(arg0, float)
        return True

    def servoStop(self, a: float = 10.0) -> bool:
        self.c.record("servoStop", a)
        return True

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        self.c.record("stopJ", a, asynchronous)

    def stopScript(self) -> None:
        self.c.record("stopScript")

    def reuploadScript(self) -> bool:
        self.c.record("reuploadScript")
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
        return 7 if self.c.emergency_stop else 3 if self.c.protective_stop else 1  # UR safety-mode codes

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
