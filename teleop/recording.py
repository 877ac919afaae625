"""A recording session: operator -> retargeter -> rig -> episode files, episode after episode.

Each episode: reset the rig (seeded), run the teleop loop for ``seconds`` (or until stopped), stream
every control tick (state, action, images, wrist poses, fingertips) and every raw operator sample to an
:class:`~recorder.episode_writer.EpisodeWriter`, then keep it with the task's success and stages — or
discard or re-record it, as the operator decides (``teleop.session_control``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from recorder.episode_writer import EpisodeMeta, EpisodeWriter, RecorderConfig
from retarget.operator_frame import OperatorFrame
from retarget.profile import CalibrationProfile
from retarget.retargeter import RetargetConfig, Retargeter, RetargetResult
from robots.errors import ConfigError, DeviceError
from robots.rig import Observation, Rig
from teleop.command_noise import CommandNoise, CommandNoiseProcess
from teleop.loop import LoopStats, TeleopLoop
from teleop.session_control import HELP, AutoControl, Command, QueueControl
from teleop.sources import OperatorSource


@dataclass
class EpisodeResult:
    path: Path
    frames: int
    seconds: float
    achieved_fps: float
    success: bool | None  # None: kept unjudged on a rig that cannot judge (hardware)
    stages: dict[str, bool]
    dropped_frames: int
    holds: int


@dataclass
class SessionTick:
    """One recorded control tick as a watcher (the dashboard) sees it; handed over on the loop's thread,
    so a watcher must only copy what it needs and return (it must never block)."""

    episode: int  # number of the episode being recorded, from 1
    episodes: int  # episodes asked for
    kept: int  # episodes kept so far
    k: int  # control tick within the episode
    obs: Observation
    result: RetargetResult
    operator: OperatorFrame  # the operator's latest state this tick
    counts: dict[str, int]  # the episode writer's counts (dropped frames and samples)
    stats: LoopStats


def episode_meta(
    rig: Rig, operator: str, profile: CalibrationProfile | None, task: str | None = None
) -> EpisodeMeta:
    """What every episode recorded on ``rig`` says about itself (the seed is set per episode).

    ``task`` names what the operator records where the rig sets up no task of its own (hardware); on
    the simulated rig it must agree with the rig's task.
    """
    own = rig.task_name
    if task is not None and own is not None and task != own:
        raise ConfigError(f"--task {task!r} but the rig is set up for {own!r}")
    return EpisodeMeta(
        task=own or task or "none",
        instruction=rig.task_instruction,
        fps=rig.fps,
        camera_names=tuple(rig.camera_names),
        operator=operator,
        calibration_profile=profile.to_json() if profile is not None else None,
        object_names=tuple(rig.object_poses()),
        rig=rig.describe(),
        device_clocks=rig.records_device_clocks,
    )


def record_episodes(
    rig: Rig,
    make_source: Callable[[int], OperatorSource],
    out: str | Path,
    episodes: int,
    seconds: float,
    *,
    profile: CalibrationProfile | None = None,
    operator: str = "scripted",
    realtime: bool = False,
    retarget_on: str = "tick",
    recorder: RecorderConfig | None = None,
    seed: int = 0,
    control: QueueControl | None = None,
    log: Callable[[str], None] = print,
    on_tick: Callable[[SessionTick], None] | None = None,
    instruction: Callable[[], str] | None = None,
    command_noise: CommandNoise | None = None,
    task: str | None = None,
) -> list[EpisodeResult]:
    """Record ``episodes`` episodes of ``seconds`` each into ``out``; returns what was kept.

    ``retarget_on``: "tick" (retarget once per control tick) or "sample" (real time only: every operator
    sample is retargeted and commanded as it arrives, see :mod:`teleop.sample_driven`).
    ``on_tick`` sees every recorded tick (the dashboard publishes it); ``instruction``, when given, is
    read at each episode's start and replaces the task's instruction in that episode's attributes.
    ``command_noise`` (DART): the rig is sent each command plus that noise (seeded by the episode's
    seed), and every frame records its noise beside the clean command (:mod:`teleop.command_noise`).
    ``task``: what is being recorded on a rig that sets up no task itself (hardware).

    Outcome: where the rig judges (a simulated task's tracker) its success and stages are written;
    where it cannot (hardware), the operator's decision is: keep as success, keep as failure, or keep
    unjudged (``success_known`` false). An automatic session on hardware keeps every episode unjudged.
    """
    if episodes < 1 or seconds <= 0:
        raise ConfigError(f"episodes must be >= 1 and seconds > 0, got {episodes}, {seconds}")
    profile = profile or CalibrationProfile.default(operator)
    meta = episode_meta(rig, operator, profile, task)
    if command_noise is not None:
        meta = dataclasses.replace(meta, command_noise=command_noise.to_json())
    retargeter = Retargeter(profile, RetargetConfig(fps=rig.fps))
    session = _Session(
        rig, make_source, Path(out), episodes, seconds, retargeter, meta, realtime, retarget_on, recorder,
        control or AutoControl(), log, on_tick, instruction, command_noise,
    )  # fmt: skip
    return session.run(seed)


@dataclass
class _Take:
    """One recorded attempt at an episode, not yet kept or discarded."""

    writer: EpisodeWriter
    stats: LoopStats
    wall_start: float
    quit: bool  # the operator quit during it


@dataclass
class _Session:
    """What every episode of a recording session shares, and the session's steps."""

    rig: Rig
    make_source: Callable[[int], OperatorSource]
    out: Path
    episodes: int
    seconds: float
    retargeter: Retargeter
    meta: EpisodeMeta
    realtime: bool
    retarget_on: str
    recorder: RecorderConfig | None
    control: QueueControl
    log: Callable[[str], None]
    on_tick: Callable[[SessionTick], None] | None
    instruction: Callable[[], str] | None
    command_noise: CommandNoise | None
    kept: list[EpisodeResult] = dataclasses.field(default_factory=list)

    def run(self, seed: int) -> list[EpisodeResult]:
        attempts, immediate = 0, False  # a re-record starts without waiting for "start"
        while len(self.kept) < self.episodes:
            self.rig.hold("between episodes")  # hardware stays put on purpose while nobody commands it
            if not self.control.auto and not immediate:
                self.log(f"[record] episode {len(self.kept) + 1}/{self.episodes} ready. {HELP}")
                if _wait_for(self.control, (Command.START, Command.QUIT)) is Command.QUIT:
                    break
            attempts += 1
            take = self._record(seed + len(self.kept), attempts - 1)  # a retry records the same scene
            if take.quit:
                take.writer.discard()
                self.log("[record] quit: the episode in progress was discarded")
                break
            decision = self._decision(take.stats)
            immediate = decision is Command.RERECORD
            if decision in KEEPS:
                self.kept.append(self._keep(take, decision))
                continue
            take.writer.discard()
            self.log(f"[record] {decision.value}: episode discarded")
            if decision is Command.QUIT:
                break
        return self.kept

    def _writer(self, episode_seed: int) -> EpisodeWriter:
        ep_meta = dataclasses.replace(self.meta, seed=episode_seed)
        if self.instruction is not None:
            ep_meta = dataclasses.replace(ep_meta, instruction=self.instruction() or self.meta.instruction)
        return EpisodeWriter(self.out, ep_meta, self.recorder)

    def _record(self, episode_seed: int, attempt: int) -> _Take:
        """Record one episode on the scene of ``episode_seed`` with the ``attempt``-th source."""
        rig = self.rig
        rig.reset(episode_seed)
        writer = self._writer(episode_seed)
        source = self.make_source(attempt)
        listener = writer.add_operator_sample
        source.state.add_listener(listener)
        noise = None
        if self.command_noise is not None:
            noise = CommandNoiseProcess(self.command_noise, rig.fps, episode_seed)
        loop = TeleopLoop(rig, source, self.retargeter, realtime=self.realtime, retarget_on=self.retarget_on,
                          command_noise=noise)  # fmt: skip
        t_start = time.perf_counter()
        stopped: list[Command] = []
        self.control.recording = True
        # a source already running belongs to the session (the operator link: one receiver, one replay
        # window, heartbeats watched between episodes too); any other is started for this episode
        owned = self.realtime and not getattr(source, "running", False)
        try:
            if owned:
                source.start()
            rig.drain_servo_samples()  # the ticks before this episode are not its own
            rig.resume()
            ticks = round(self.seconds * rig.fps)
            stats = loop.run(
                ticks, self._on_step(writer, loop, t_start), stop=self._should_stop(source, stopped)
            )
        except BaseException as exc:
            self._ended_by_error(writer, exc)
            raise
        finally:
            rig.hold("between episodes")
            self.control.recording = False
            if owned:
                source.stop()
            source.state.remove_listener(listener)
        return _Take(writer, stats, t_start, quit=bool(stopped) and stopped[-1] is Command.QUIT)

    def _should_stop(self, source: OperatorSource, stopped: list[Command]) -> Callable[[], bool]:
        def should_stop() -> bool:
            done = getattr(source, "done", None)  # a script or a replay that has run to its end
            if done is not None and done.is_set():
                return True
            cmd = self.control.poll()
            if cmd in (Command.STOP, Command.QUIT):
                stopped.append(cmd)
                return True
            return False

        return should_stop

    def _on_step(self, writer: EpisodeWriter, loop: TeleopLoop, t_start: float):
        rig, period = self.rig, round(1e9 / self.rig.fps)

        def on_step(k, obs, result) -> None:
            t_frame = None if self.realtime else loop.t0_ns + k * period
            writer.add_frame(obs, result.command, t_ns=t_frame, object_poses=rig.object_poses(),
                             command_noise=loop.last_noise)  # fmt: skip
            for side, samples in rig.drain_servo_samples().items():  # hardware: each arm's servo ticks
                for t_s, ctl_t, q in samples:
                    writer.add_arm_servo_sample(side, t_s, ctl_t, q)
            n = len(self.kept)
            if self.on_tick is not None:
                op = loop.source.latest(obs.t_ns)
                self.on_tick(SessionTick(n + 1, self.episodes, n, k, obs, result, op, dict(writer.counts),
                                         loop.stats))  # fmt: skip
            if k % round(rig.fps) == 0:
                fps = (k + 1) / max(time.perf_counter() - t_start, 1e-9)
                self.log(
                    f"[record] episode {n + 1}/{self.episodes}  {k / rig.fps:5.1f}/{self.seconds:.0f} s  "
                    f"{fps:5.1f} fps  dropped {writer.counts['dropped_frames']}  "
                    f"holds {loop.stats.arm_hold_ticks}  backlog {writer.backlog}"
                )

        return on_step

    def _ended_by_error(self, writer: EpisodeWriter, exc: BaseException) -> None:
        self.rig.hold("the episode ended by an error")  # first: the arms stop where they are
        fault = _device_fault(exc)
        if fault is not None and writer.counts["frames"] > 0:  # what was recorded is kept, unjudged
            path = writer.finish(counts={"ended_by_fault": f"{type(fault).__name__}: {fault}"})
            self.log(f"[record] a device fault ended the episode; its {writer.counts['frames']} frames are "
                     f"kept in {path.name} (unjudged): {fault}")  # fmt: skip
        else:
            writer.discard()

    def _decision(self, stats: LoopStats) -> Command:
        if self.control.auto:
            return Command.KEEP
        done = stats.ticks / self.rig.fps
        judge = "" if self.rig.task_outcome() is not None else " [s] keep as success [f] keep as failure"
        self.log(f"[record] stopped after {done:.1f} s: [k] keep{judge} [d] discard [r] re-record [q] quit")
        return _wait_for(self.control, (*KEEPS, Command.DISCARD, Command.RERECORD, Command.QUIT))

    def _keep(self, take: _Take, decision: Command) -> EpisodeResult:
        stats, writer = take.stats, take.writer
        outcome = self.rig.task_outcome()
        if outcome is not None:  # the rig judges: the operator's keep says nothing more
            success, reached = outcome.success, outcome.stages
        else:
            success, reached = _OPERATOR_VERDICT[decision], {}
        path = writer.finish(
            success=success,
            stages=reached,
            counts={
                "late_ticks": stats.late_ticks,
                "arm_hold_ticks": stats.arm_hold_ticks,
                "hand_hold_ticks": stats.hand_hold_ticks,
                "rejected_commands": self.rig.filter.counts["rejected"],
            },
        )
        wall = time.perf_counter() - take.wall_start
        res = EpisodeResult(path, stats.ticks, wall, stats.ticks / wall, success, reached,
                            writer.counts["dropped_frames"], stats.arm_hold_ticks)  # fmt: skip
        self.log(f"[record] kept {path.name}: {res.frames} frames, success={res.success}, stages={reached}")
        return res


def _device_fault(exc: BaseException) -> DeviceError | None:
    """The hardware fault behind ``exc`` (itself, or what a worker thread raised), or None."""
    while exc is not None:
        if isinstance(exc, DeviceError):
            return exc
        exc = exc.__cause__  # type: ignore[assignment]
    return None


KEEPS = (Command.KEEP, Command.KEEP_SUCCESS, Command.KEEP_FAILURE)
# what a keep says of the outcome on a rig that cannot judge it (None: unjudged, ``success_known`` false)
_OPERATOR_VERDICT: dict[Command, bool | None] = {
    Command.KEEP: None,
    Command.KEEP_SUCCESS: True,
    Command.KEEP_FAILURE: False,
}


def _wait_for(control: QueueControl, wanted: tuple[Command, ...]) -> Command:
    while True:
        cmd = control.wait(timeout=0.1)
        if cmd in wanted:
            return cmd  # type: ignore[return-value]
