"""One UR5 arm over RTDE (the ``ur-rtde`` library): a servo thread streams ``servoJ`` at the controller's
rate, interpolating the policy's slower targets.

Why a thread: the controller expects a servo set point every controller cycle (125 Hz on CB3, 500 Hz on
e-Series) and brakes hard when they stop coming, while the policy and recorder run at 30 Hz. Each new
target starts a linear ramp from the position last sent to the target over one control period; every
tick is then limited to the software joint-velocity limit and refused (held) if the wrist flange would
leave the software workspace box. The deadman watches the age of the latest target: older than
``hold_after_s`` the arm holds where it is, older than ``stop_after_s`` it decelerates with
``servoStop`` and stays stopped until re-armed.

Every way the stream can fail ends in a latched stop, never in a dead thread that leaves a stale set
point: an exception in the servo thread, ``servoJ`` returning False (the control script is not
running), a lost connection, the program no longer running, and any safety status bit other than
normal mode (protective, safeguard and emergency stops, reduced mode, recovery mode, violation, fault,
stopped due to safety) — each is surfaced as :class:`SafetyStopError` on the next command. The
controller-side watchdog (``setWatchdog``) is armed and kicked every servo tick, so a host that hangs
or is killed stops the arm from the controller's side. ``servoStop`` is sent only from the servo
thread (a stop asked from another thread is handed to it), so no ``servoJ`` can follow a stop.

The ur-rtde calls used (its documented Python API): ``RTDEControlInterface(hostname, frequency)``,
``initPeriod()``, ``servoJ(q, speed, acceleration, time, lookahead_time, gain)``, ``waitPeriod(t)``,
``servoStop(a)``, ``setWatchdog(min_frequency)``, ``kickWatchdog()``, ``isConnected()``,
``isProgramRunning()``, ``stopScript()``, ``reuploadScript()``, ``disconnect()``;
``RTDEReceiveInterface(hostname, frequency)``, ``getActualQ()``, ``getActualQd()``, ``getTimestamp()``,
``getSafetyStatusBits()``, ``getSafetyMode()``, ``isConnected()``, ``disconnect()``.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robots.errors import ConfigError, DeviceError, SafetyStopError
from robots.hardware_import import import_hardware
from robots.layout import ARM_SLICES, joint_limits
from robots.rig_description import RigDescription
from robots.serial_chain import SerialChain
from robots.sharpa_wave import Side, root_link

SERVO_HZ = {"cb3": 125.0, "e-series": 500.0}
# RTDE ``safety_status_bits``: every bit but "normal mode" (bit 0) stops the stream; reduced mode too,
# since set points sized for normal limits would run into a protective stop under reduced ones
SAFETY_STOP_BITS = {
    1: "reduced mode", 2: "protective stop", 3: "recovery mode", 4: "safeguard stop",
    5: "system emergency stop", 6: "robot emergency stop", 7: "emergency stop", 8: "safety violation",
    9: "safety fault", 10: "stopped due to safety",
}  # fmt: skip


@dataclass(frozen=True)
class UrServoConfig:
    """How one arm is servoed."""

    controller: str = "e-series"  # "cb3" (125 Hz servo rate) or "e-series" (500 Hz)
    lookahead_time: float = 0.1  # servoJ lookahead, s (ur-rtde accepts 0.03..0.2): larger is smoother
    gain: float = 300.0  # servoJ proportional gain (100..2000): larger tracks tighter
    max_joint_velocity: float = 1.0  # software joint-speed limit on the servo stream, rad/s
    hold_after_s: float = 0.1  # deadman: a target older than this makes the arm hold
    stop_after_s: float = 0.5  # deadman: older than this, servoStop and stay stopped
    servo_stop_deceleration: float = 10.0  # m/s^2 passed to servoStop (ur_rtde: tool-space deceleration)
    workspace_min: tuple[float, float, float] = (-0.4, -0.9, 0.0)  # flange box in the rig base frame, m
    workspace_max: tuple[float, float, float] = (1.0, 0.9, 1.2)
    # controller-side watchdog: no kick for 1/this s and the controller stops the program itself (a host
    # that hangs or dies); as long as the deadman's stop, so that a busy Python host (the GIL held by a
    # compile or a torch call) is not stopped sooner by the controller than by its own deadman
    watchdog_min_hz: float = 2.0

    def __post_init__(self) -> None:
        if self.controller not in SERVO_HZ:
            raise ConfigError(f"controller must be one of {sorted(SERVO_HZ)}, got {self.controller!r}")
        if not 0.03 <= self.lookahead_time <= 0.2:
            raise ConfigError(f"lookahead_time must be in [0.03, 0.2] s, got {self.lookahead_time}")
        if not 100 <= self.gain <= 2000:
            raise ConfigError(f"gain must be in [100, 2000], got {self.gain}")
        if not 0 < self.max_joint_velocity <= math.pi:
            raise ConfigError(f"max_joint_velocity must be in (0, pi] rad/s, got {self.max_joint_velocity}")
        if not 0 < self.hold_after_s < self.stop_after_s:
            raise ConfigError(
                f"need 0 < hold_after_s < stop_after_s, got {self.hold_after_s} and {self.stop_after_s}"
            )
        if not self.watchdog_min_hz > 0:
            raise ConfigError(f"watchdog_min_hz must be > 0, got {self.watchdog_min_hz}")
        if not self.servo_stop_deceleration > 0:
            raise ConfigError(f"servo_stop_deceleration must be > 0, got {self.servo_stop_deceleration}")
        if not all(lo < hi for lo, hi in zip(self.workspace_min, self.workspace_max, strict=True)):
            raise ConfigError(
                f"workspace_min {self.workspace_min} must be below workspace_max {self.workspace_max}"
            )

    @property
    def servo_hz(self) -> float:
        return SERVO_HZ[self.controller]


RtdeFactory = Callable[[str, float], tuple[object, object]]  # (ip, hz) -> (control, receive)


def connect_rtde(ip: str, hz: float) -> tuple[object, object]:
    """Open the real RTDE interfaces (receive first: it does not move the robot)."""
    rtde_receive = import_hardware("rtde_receive", "the UR5 arm driver (ur-rtde)")
    rtde_control = import_hardware("rtde_control", "the UR5 arm driver (ur-rtde)")
    try:
        receive = rtde_receive.RTDEReceiveInterface(ip, hz)
        control = rtde_control.RTDEControlInterface(ip, hz)
    except RuntimeError as exc:
        raise DeviceError(f"cannot connect to the UR controller at {ip} over RTDE: {exc}") from exc
    return control, receive


@dataclass
class ArmCounters:
    """Every intervention of the servo thread, counted."""

    ticks: int = 0
    targets: int = 0
    velocity_limited: int = 0  # ticks where the joint-velocity limit shortened the step
    workspace_refused: int = 0  # ticks held because the flange would leave the workspace box
    deadman_holds: int = 0  # transitions into hold on a stale target
    overruns: int = 0  # servo periods (tick start to tick start) longer than 1.5 nominal periods
    max_period_s: float = 0.0  # the longest servo period seen
    events: list[str] = field(default_factory=list)


class UrArm:
    """A UR5 arm streaming servoJ from its own thread."""

    def __init__(
        self,
        side: Side,
        ip: str,
        config: UrServoConfig | None = None,
        control_period: float = 1 / 30,
        connect: RtdeFactory = connect_rtde,
        description: RigDescription | None = None,
    ):
        self.side, self.ip = side, ip
        self.config = config or UrServoConfig()
        self.control_period = control_period
        self._connect = connect
        desc = description or RigDescription()
        self._chain = SerialChain(desc.arm_wrist_tree(side), root_link(side))
        self._T_base_armbase = desc.T_base_armbase(side)
        lim = joint_limits()
        sl = ARM_SLICES[side]
        self._lower, self._upper = lim.lower[sl].copy(), lim.upper[sl].copy()
        self._vmax = np.minimum(lim.velocity[sl], self.config.max_joint_velocity)
        self._box = (np.asarray(self.config.workspace_min), np.asarray(self.config.workspace_max))
        self.counters = ArmCounters()
        self.control = self.receive = None
        self._lock = threading.Lock()
        self._stop_thread = threading.Event()
        self._thread: threading.Thread | None = None
        self._q_sent: np.ndarray | None = None
        self._ramp_start = self._ramp_end = None
        self._ramp_t0 = 0.0
        self._last_target_s = 0.0
        self._held = False  # deadman hold (clears on a fresh target)
        self._frozen = False  # external hold (the link watchdog); clears on resume()
        self._stop_request: str | None = None  # a stop asked from another thread, for the servo thread
        # every servo tick's (host ns, controller clock s, measured q): the recorder drains them; bounded,
        # so nobody draining costs nothing but the oldest samples
        self._samples: collections.deque = collections.deque(maxlen=round(4 * self.config.servo_hz))
        self.stopped_reason: str | None = None

    # --- lifecycle -------------------------------------------------------------------------------
    def start(self) -> UrArm:
        self.control, self.receive = self._connect(self.ip, self.config.servo_hz)
        self._check_safety()
        q = self._actual_q()
        if not np.all((q >= self._lower - 1e-3) & (q <= self._upper + 1e-3)):
            raise DeviceError(
                f"{self.side} arm at {self.ip} starts outside the joint limits: q = {q.round(3)}"
            )
        if not self.in_workspace(q):
            p = self.flange_position(q).round(3)
            raise DeviceError(
                f"{self.side} arm at {self.ip}: the flange is at {p.tolist()} m, outside the workspace box "
                f"{list(self.config.workspace_min)}..{list(self.config.workspace_max)} (rig base frame); "
                "jog it inside on the pendant, or fix the box in the rig file"
            )
        self.start_streaming_from_actual()
        return self

    def close(self) -> None:
        """Stop servoing (decelerating), end the script and disconnect. Safe to call twice."""
        self._stop_thread.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.control is not None:
            if self.stopped_reason is None:
                self.control.servoStop(self.config.servo_stop_deceleration)
            self.control.stopScript()
            self.control.disconnect()
            self.receive.disconnect()
            self.control = self.receive = None

    # --- commands ----------------------------------------------------------------------------------
    def set_target(self, q: np.ndarray) -> None:
        """A new 6-joint target (already clamped and rate-limited by the rig); starts a ramp to it."""
        why = self.stopped_reason or self._stop_request
        if why is not None:
            raise SafetyStopError(f"{self.side} arm stopped: {why}")
        q = np.clip(np.asarray(q, float), self._lower, self._upper)
        now = time.monotonic()
        with self._lock:
            self.counters.targets += 1
            self._last_target_s = now
            if self._frozen:
                return
            self._ramp_start, self._ramp_end, self._ramp_t0 = self._q_sent.copy(), q, now
            self._held = False

    def hold(self, reason: str) -> None:
        """Hold the current position and ignore targets until :meth:`resume` (e.g. the link is silent)."""
        with self._lock:
            if not self._frozen:
                self.counters.events.append(f"hold: {reason}")
            self._frozen = True
            self._ramp_start, self._ramp_end = self._q_sent.copy(), self._q_sent.copy()

    def resume(self) -> None:
        with self._lock:
            self._frozen = False
            self._last_target_s = time.monotonic()

    def stop(self, reason: str) -> None:
        """Decelerate and stay stopped until :meth:`rearm`. Callable from any thread: while the servo
        thread runs, it sends the ``servoStop`` (so no ``servoJ`` of its can follow); otherwise it is sent
        here."""
        with self._lock:
            if self.stopped_reason is not None or self._stop_request is not None:
                return
            thread = self._thread
            if thread is not None and thread.is_alive() and thread is not threading.current_thread():
                self._stop_request = reason
                return
            self._latch(reason)
        self._send_servo_stop()

    def rearm(self) -> None:
        """Resume after a stop whose cause is cleared (protective stops are unlocked on the pendant first)."""
        self._check_safety(latch=False)
        if self.stopped_reason is None:
            return
        if self._thread is not None:
            self._stop_thread.set()
            self._thread.join(timeout=2.0)
        if not self.control.reuploadScript():
            raise DeviceError(f"{self.side} arm at {self.ip}: reuploading the control script failed")
        self.stopped_reason = None
        self._stop_request = None
        self._frozen = False
        self.start_streaming_from_actual()

    def start_streaming_from_actual(self) -> None:
        q = self._actual_q()
        with self._lock:
            self._q_sent, self._ramp_start, self._ramp_end = q.copy(), q.copy(), q.copy()
            self._last_target_s = time.monotonic()
        if not self.control.setWatchdog(self.config.watchdog_min_hz):
            raise DeviceError(f"{self.side} arm at {self.ip}: the controller refused to arm its watchdog")
        self._stop_thread.clear()
        self._thread = threading.Thread(target=self._servo_loop, name=f"UrArm-{self.side}", daemon=True)
        self._thread.start()

    # --- state -----------------------------------------------------------------------------------
    def drain_samples(self) -> list[tuple[int, float, np.ndarray]]:
        """The servo ticks recorded since the last call, oldest first."""
        out = []
        while True:
            try:
                out.append(self._samples.popleft())
            except IndexError:
                return out

    def read(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(q, qd, controller time stamp in s)."""
        return (
            self._actual_q(),
            np.asarray(self.receive.getActualQd(), float),
            float(self.receive.getTimestamp()),
        )

    def flange_position(self, q: np.ndarray) -> np.ndarray:
        """The wrist flange in the rig base frame."""
        return (self._T_base_armbase @ self._chain.fk(q))[:3, 3]

    def in_workspace(self, q: np.ndarray) -> bool:
        p = self.flange_position(q)
        return bool(np.all(p >= self._box[0]) and np.all(p <= self._box[1]))

    @property
    def q_sent(self) -> np.ndarray:
        with self._lock:
            return self._q_sent.copy()

    @property
    def holding(self) -> bool:
        return self._held or self._frozen

    def _actual_q(self) -> np.ndarray:
        q = np.asarray(self.receive.getActualQ(), float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise DeviceError(f"{self.side} arm at {self.ip} returned an invalid joint state {q}")
        return q

    def _safety_problem(self) -> str | None:
        """Why the controller cannot take set points now (the safety system, the connection), or None."""
        if not (self.receive.isConnected() and self.control.isConnected()):
            return "the RTDE connection to the controller is lost"
        bits = int(self.receive.getSafetyStatusBits())
        for bit, name in SAFETY_STOP_BITS.items():
            if bits & (1 << bit):
                return (
                    f"{name} reported by the controller (safety status bits {bits:#05x}, "
                    f"safety mode {self.receive.getSafetyMode()})"
                )
        return None

    def _check_safety(self, latch: bool = True) -> None:
        reason = self._safety_problem()
        if reason is None:
            return
        if latch:
            with self._lock:
                if self.stopped_reason is None:
                    self._latch(reason)
        raise SafetyStopError(f"{self.side} arm at {self.ip}: {reason}")

    def _latch(self, reason: str) -> None:  # with the lock held
        self.stopped_reason = reason
        self.counters.events.append(f"stop: {reason}")

    def _send_servo_stop(self) -> None:
        """Decelerate, unless the controller has already stopped the arm (it would refuse)."""
        c = self.control
        if c is None:
            return
        try:
            if self._safety_problem() is None:
                c.servoStop(self.config.servo_stop_deceleration)
        except Exception as exc:  # the stop is latched either way; say why the deceleration failed
            self.counters.events.append(f"servoStop failed: {type(exc).__name__}: {exc}")

    # --- the servo thread --------------------------------------------------------------------------
    def _servo_loop(self) -> None:
        try:
            self._stream()
        except Exception as exc:  # a fault of the thread itself: latched, and the arm decelerates
            with self._lock:
                if self.stopped_reason is None:
                    self._latch(f"servo thread failed: {type(exc).__name__}: {exc}")
            self._send_servo_stop()

    def _stream(self) -> None:
        cfg = self.config
        dt = 1.0 / cfg.servo_hz
        c = self.control
        last_tick: float | None = None
        while not self._stop_thread.is_set() and self.stopped_reason is None:
            t_start = c.initPeriod()
            tick_s = time.monotonic()
            if last_tick is not None:
                period = tick_s - last_tick
                self.counters.max_period_s = max(self.counters.max_period_s, period)
                if period > 1.5 * dt:
                    self.counters.overruns += 1
            last_tick = tick_s
            with self._lock:
                asked = self._stop_request
                if asked is not None:
                    self._latch(asked)
            if asked is not None:  # a stop from another thread: decelerate from here, then nothing more
                self._send_servo_stop()
                break
            problem = self._safety_problem()
            if problem is not None:
                with self._lock:
                    self._latch(problem)
                self._send_servo_stop()  # only where the controller still takes it (a lost program)
                break
            q_next = self._next_set_point(tick_s, dt)
            if q_next is None:  # the deadman stopped the arm
                self._send_servo_stop()
                break
            if not c.servoJ(q_next.tolist(), 0.0, 0.0, dt, cfg.lookahead_time, cfg.gain):
                running = c.isProgramRunning()
                with self._lock:
                    self._latch("servoJ refused by the controller" + ("" if running else
                                " (the control script is not running)"))  # fmt: skip
                self._send_servo_stop()
                break
            c.kickWatchdog()
            self.counters.ticks += 1
            r = self.receive
            self._samples.append(
                (time.monotonic_ns(), float(r.getTimestamp()), np.asarray(r.getActualQ(), float))
            )
            c.waitPeriod(t_start)

    def _next_set_point(self, now: float, dt: float) -> np.ndarray | None:
        cfg = self.config
        with self._lock:
            age = now - self._last_target_s
            if not self._frozen and age > cfg.stop_after_s:
                self.stopped_reason = f"deadman: no target for {age:.3f} s (stop after {cfg.stop_after_s} s)"
                self.counters.events.append(f"stop: {self.stopped_reason}")
                return None
            if not self._frozen and age > cfg.hold_after_s:
                if not self._held:
                    self._held = True
                    self.counters.deadman_holds += 1
                    self.counters.events.append(f"hold: deadman, target {age:.3f} s old")
                return self._q_sent.copy()
            alpha = min(1.0, (now - self._ramp_t0) / self.control_period)
            goal = self._ramp_start + alpha * (self._ramp_end - self._ramp_start)
            max_step = self._vmax * dt
            step = np.clip(goal - self._q_sent, -max_step, max_step)
            if np.any(np.abs(goal - self._q_sent) > max_step + 1e-12):
                self.counters.velocity_limited += 1
            q_next = self._q_sent + step
            if not self.in_workspace(q_next):
                self.counters.workspace_refused += 1
                return self._q_sent.copy()
            self._q_sent = q_next
            return q_next.copy()
