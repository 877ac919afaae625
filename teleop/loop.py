"""The teleoperation loop: operator source -> retargeter -> rig, at the rig's fps.

``realtime=True`` paces ticks with the host clock (live devices, the real rig). ``realtime=False``
runs on a virtual clock that advances one period per tick; clocked sources (scripted, replay) are
advanced on the same clock, so simulation and operator stay in step however fast the simulation runs.
Either way the loop only reads the latest operator sample: it never waits on a device.

``retarget_on="sample"`` (real time only) moves retargeting off the tick: every operator sample is
retargeted and commanded as it arrives (:mod:`teleop.sample_driven`), and the tick only steps the rig,
observes and reports the latest command. That takes the wait for the next tick (up to a period) out
of the operator-to-robot latency.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from retarget.retargeter import Retargeter, RetargetResult
from robots.errors import ConfigError
from robots.rig import Observation, Rig
from teleop.command_noise import CommandNoiseProcess
from teleop.errors import StationError
from teleop.sample_driven import SampleDrivenRetargeting
from teleop.sources import OperatorSource, _Clocked

RETARGET_ON = ("tick", "sample")


@dataclass
class LoopStats:
    ticks: int = 0
    late_ticks: int = 0  # ticks that started more than half a period late (realtime only)
    arm_hold_ticks: int = 0
    hand_hold_ticks: int = 0
    latency_ns: list[int] = field(
        default_factory=list
    )  # newest sample's arrival -> command sent, per command
    retargeted_frames: int = 0  # retargeter calls (one per tick, or one per sample burst)
    wall_s: float = 0.0

    @property
    def achieved_fps(self) -> float:
        return self.ticks / self.wall_s if self.wall_s > 0 else 0.0


# called every tick with the observation measured at its start and the command issued after it, before
# the rig steps (so a simulated task's object poses still belong to that observation)
StepCallback = Callable[[int, Observation, RetargetResult], None]


class TeleopLoop:
    def __init__(
        self,
        rig: Rig,
        source: OperatorSource,
        retargeter: Retargeter,
        *,
        realtime: bool = True,
        retarget_on: str = "tick",
        command_noise: CommandNoiseProcess | None = None,
    ):
        """``command_noise`` (DART, :mod:`teleop.command_noise`): each tick the rig is sent the
        retargeted command plus the process's next sample (``last_noise``), while the result handed to
        ``on_step`` keeps the clean command, the label."""
        if retarget_on not in RETARGET_ON:
            raise ConfigError(f"retarget_on must be one of {RETARGET_ON}, got {retarget_on!r}")
        if retarget_on == "sample" and not realtime:
            raise ConfigError(
                "retarget_on='sample' needs realtime=True (a virtual clock has no sample arrivals)"
            )
        self.rig, self.source, self.retargeter, self.realtime = rig, source, retargeter, realtime
        self.retarget_on = retarget_on
        if command_noise is not None and retarget_on == "sample":
            raise ConfigError("command noise is added per tick; it needs retarget_on='tick'")
        self.command_noise = command_noise
        self.last_noise: np.ndarray | None = None  # the noise sent with this tick's command
        self.stats = LoopStats()
        self.t0_ns = 0  # host clock (ns) when run() started: tick k is due at t0_ns + k periods

    def run(
        self, ticks: int, on_step: StepCallback | None = None, stop: Callable[[], bool] | None = None
    ) -> LoopStats:
        """Run ``ticks`` control periods (fewer if ``stop()`` turns true)."""
        period_ns = round(1e9 / self.rig.fps)
        obs = self.rig.observe()  # the retargeter starts from where the rig is
        self.retargeter.reset(obs.target if obs.target is not None else obs.q)
        self.t0_ns = time.monotonic_ns()
        wall0 = time.perf_counter()
        worker = None
        if self.retarget_on == "sample":
            worker = SampleDrivenRetargeting(self.rig, self.source.state, self.retargeter).start()
        try:
            self._ticks(ticks, period_ns, on_step, stop, worker)
        finally:
            if worker is not None:
                worker.stop()
                self.stats.latency_ns = list(worker.latency_ns)
                self.stats.retargeted_frames = worker.frames
        self.stats.wall_s = time.perf_counter() - wall0
        return self.stats

    def _ticks(self, ticks, period_ns, on_step, stop, worker: SampleDrivenRetargeting | None) -> None:
        for k in range(ticks):
            if stop is not None and stop():
                break
            due = self.t0_ns + k * period_ns
            if self.realtime:
                while (wait := due - time.monotonic_ns()) > 0:
                    time.sleep(wait * 1e-9)
                if time.monotonic_ns() - due > period_ns // 2:
                    self.stats.late_ticks += 1
                now = time.monotonic_ns()
            else:
                now = due
                if isinstance(self.source, _Clocked):
                    self.source.advance_to(now, self.t0_ns)
            # observe, then act (as LeRobot records): the tick's observation is taken before its
            # command, so a recorded frame pairs what was measured with the command issued after it
            obs = self.rig.observe()
            if worker is None:
                arrived = self.source.state.newest_arrival_ns  # host time the newest sample came in
                frame = self.source.latest(now)
                result = self.retargeter.step(frame, now_ns=now)
                if self.command_noise is None:
                    self.rig.command(result.command)
                else:
                    self.last_noise = self.command_noise.sample()
                    self.rig.command(result.command + self.last_noise)
                if self.realtime:
                    if arrived > 0:
                        self.stats.latency_ns.append(time.monotonic_ns() - arrived)
                else:  # virtual clock: samples are stamped on it
                    newest = max([*frame.wrist_t_ns.values(), *frame.glove_t_ns.values()])
                    if newest > 0:
                        self.stats.latency_ns.append(now + int(result.compute_s * 1e9) - newest)
                self.stats.retargeted_frames += 1
            else:
                if worker.error is not None:
                    raise StationError("sample-driven retargeting failed") from worker.error
                result = worker.latest()  # the command in force for the coming period
            self.stats.ticks += 1
            self.stats.arm_hold_ticks += int(result.arm_holding)
            self.stats.hand_hold_ticks += int(result.hand_holding)
            if on_step is not None:
                on_step(k, obs, result)
            self.rig.step()

    def latency_summary(self) -> dict[str, float]:
        lat = np.array(self.stats.latency_ns, dtype=float) * 1e-6
        if lat.size == 0:
            return {"median_ms": float("nan"), "p99_ms": float("nan")}
        return {"median_ms": float(np.median(lat)), "p99_ms": float(np.percentile(lat, 99))}
