"""Sample-driven retargeting: every operator sample is retargeted and sent to the rig as it arrives.

In the tick-driven loop a sample waits for the next control tick (up to one period, 33 ms at 30 fps)
before it moves the robot. Here a thread wakes on each sample a device thread hands over (through the
:class:`~teleop.operator_state.OperatorState` listener), runs the retargeter on the latest state and
sends the command at once, so the latency from sample in to command out is the retargeting itself
plus one thread wake-up. On the real rig the arms' servo threads (125 / 500 Hz) pick the command up at
their next cycle; in simulation it takes effect at the next physics step.

Safety is unchanged: the retargeter is told the time since its last command, so its per-step change
limits shrink in proportion and the joints' speed limits hold however often samples arrive. The rigs
hold the line too: their command filters limit all commands within one period together, and the real
rig sends hand targets at most ``hand_command_hz`` (a CAN hand's bus). Samples
that arrive while a frame is being retargeted are merged into the next frame (the latest state wins).

While it runs, the interpreter's thread switch interval is shortened (``switch_interval_s``, 0.5 ms by
default, from CPython's 5 ms): a woken thread otherwise waits up to 5 ms for a busy thread (the
simulation step) to give up the interpreter lock, which sets the latency's tail. It is restored on
:meth:`stop`.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np

from retarget.retargeter import Retargeter, RetargetResult
from robots.errors import ConfigError
from robots.rig import Rig
from teleop.operator_state import OperatorState


class SampleDrivenRetargeting:
    """A thread that retargets on every operator sample and commands the rig immediately."""

    def __init__(
        self,
        rig: Rig,
        state: OperatorState,
        retargeter: Retargeter,
        *,
        idle_timeout_s: float = 0.05,
        switch_interval_s: float | None = 5e-4,
    ):
        if not idle_timeout_s > 0:
            raise ConfigError(f"idle_timeout_s must be > 0, got {idle_timeout_s}")
        if switch_interval_s is not None and not switch_interval_s > 0:
            raise ConfigError(f"switch_interval_s must be > 0 or None, got {switch_interval_s}")
        self.rig, self.state, self.retargeter = rig, state, retargeter
        self.idle_timeout_s = idle_timeout_s  # without samples, retarget anyway this often (stale -> hold)
        self.switch_interval_s = switch_interval_s  # None: leave the interpreter's setting alone
        self._saved_switch: float | None = None
        self.latency_ns: list[int] = []  # newest sample's arrival -> command sent, per retargeted frame
        self.frames = 0
        self.last_result: RetargetResult | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()  # guards last_result and the counters
        self._thread: threading.Thread | None = None
        self._last_cmd_ns: int | None = None
        self._newest_ns = 0  # newest sample already retargeted
        self.error: BaseException | None = None

    def start(self) -> SampleDrivenRetargeting:
        """Retarget the current state once, here (so :meth:`latest` always has a result), then follow."""
        self._retarget_now()
        if self.switch_interval_s is not None:
            self._saved_switch = sys.getswitchinterval()
            sys.setswitchinterval(min(self._saved_switch, self.switch_interval_s))
        self.state.add_listener(self._on_sample)
        self._thread = threading.Thread(target=self._run, name="lima-sample-retarget", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self.state.remove_listener(self._on_sample)
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._saved_switch is not None:
            sys.setswitchinterval(self._saved_switch)
            self._saved_switch = None

    def _on_sample(self, stream: str, t_ns: int, value, valid: bool) -> None:
        self._wake.set()  # called on the device thread: only a flag, never work

    def latest(self) -> RetargetResult | None:
        with self._lock:
            return self.last_result

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._wake.wait(self.idle_timeout_s)
                self._wake.clear()
                if self._stop.is_set():
                    break
                self._retarget_now()
        except BaseException as exc:  # surfaced by the loop, which stops
            self.error = exc

    def _retarget_now(self) -> None:
        arrived = self.state.newest_arrival_ns
        now = time.monotonic_ns()
        frame = self.state.snapshot(now)
        dt = None if self._last_cmd_ns is None else (now - self._last_cmd_ns) * 1e-9
        result = self.retargeter.step(frame, now_ns=now, dt_s=dt)
        self.rig.command(result.command)
        sent = time.monotonic_ns()
        self._last_cmd_ns = now
        with self._lock:
            self.last_result = result
            self.frames += 1
            if arrived > self._newest_ns:  # a frame woken by the idle timeout carries no new sample
                self.latency_ns.append(sent - arrived)
                self._newest_ns = arrived

    def latency_summary(self) -> dict[str, float]:
        with self._lock:
            lat = np.array(self.latency_ns, dtype=float) * 1e-6
        if lat.size == 0:
            return {"median_ms": float("nan"), "p99_ms": float("nan")}
        return {"median_ms": float(np.median(lat)), "p99_ms": float(np.percentile(lat, 99))}
