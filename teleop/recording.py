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
from robots.hardware_errors import DeviceError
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
        raise ValueError(f"--task {task!r} but the rig is set up for {own!r}")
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
        raise ValueError(f"episodes must be >= 1 and seconds > 0, got {episodes}, {seconds}")
    profile = profile or CalibrationProfile.default(operator)
    retargeter = Retargeter(profile, RetargetConfig(fps=rig.fps))
    meta = episode_meta(rig, operator, profile, task)
    if command_noise is not None:
        meta = dataclasses.replace(meta, command_noise=command_noise.to_json())
    ticks = round(seconds * rig.fps)
    control = control or AutoControl()
    kept: list[EpisodeResult] = []
    attempts = 0
    immediate = False  # re-record starts without waiting for "start"
    while len(kept) < episodes:
        rig.hold("between episodes")  # hardware stays put on purpose while nobody commands it
        if not control.auto and not immediate:
            log(f"[record] episode {len(kept) + 1}/{episodes} ready. {HELP}")
            cmd = _wait_for(control, (Command.START, Command.QUIT))
            if cmd is Command.QUIT:
                break
        immediate = False
        attempts += 1
        episode_seed = seed + len(kept)  # a discarded or re-recorded episode retries the same scene
        rig.reset(episode_seed)
        ep_meta = dataclasses.replace(meta, seed=episode_seed)
        if instruction is not None:
            ep_meta = dataclasses.replace(ep_meta, instruction=instruction() or meta.instruction)
        writer = EpisodeWriter(out, ep_meta, recorder)
        source = make_source(attempts - 1)
        listener = writer.add_operator_sample
        source.state.add_listener(listener)
        noise = None if command_noise is None else CommandNoiseProcess(command_noise, rig.fps, episode_seed)
        loop = TeleopLoop(
            rig, source, retargeter, realtime=realtime, retarget_on=retarget_on, command_noise=noise
        )
        period_ns = round(1e9 / rig.fps)
        t_start = time.perf_counter()
        stopped: list[Command] = []

        def should_stop(_stopped=stopped, _source=source) -> bool:
            done = getattr(_source, "done", None)  # a script or a replay that has run to its end
            if done is not None and done.is_set():
                return True
            cmd = control.poll()
            if cmd in (Command.STOP, Command.QUIT):
                _stopped.append(cmd)
                return True
            return False

        def on_step(k, obs, result, _w=writer, _loop=loop, _period=period_ns, _t=t_start):
            t_frame = None if realtime else _loop._t0_ns + k * _period
            _w.add_frame(obs, result.command, t_ns=t_frame, object_poses=rig.object_poses(),
                         command_noise=_loop.last_noise)  # fmt: skip
            for side, samples in rig.drain_servo_samples().items():  # hardware: each arm's servo ticks
                for t_s, ctl_t, q in samples:
                    _w.add_arm_servo_sample(side, t_s, ctl_t, q)
            if on_tick is not None:
                op, n = _loop.source.latest(obs.t_ns), len(kept)
                on_tick(SessionTick(n + 1, episodes, n, k, obs, result, op, dict(_w.counts), _loop.stats))
            if k % round(rig.fps) == 0:
                fps = (k + 1) / max(time.perf_counter() - _t, 1e-9)
                log(
                    f"[record] episode {len(kept) + 1}/{episodes}  {k / rig.fps:5.1f}/{seconds:.0f} s  "
                    f"{fps:5.1f} fps  dropped {_w.counts['dropped_frames']}  "
                    f"holds {_loop.stats.arm_hold_ticks}"
                )

        control.recording = True
        # a source already running belongs to the session (the operator link: one receiver, one replay
        # window, heartbeats watched between episodes too); any other is started for this episode
        owned = realtime and not getattr(source, "running", False)
        try:
            if owned:
                source.start()
            rig.drain_servo_samples()  # the ticks before this episode are not its own
            rig.resume()
            stats = loop.run(ticks, on_step, stop=should_stop)
        except BaseException as exc:
            rig.hold("the episode ended by an error")  # first: the arms stop where they are
            fault = _device_fault(exc)
            if fault is not None and writer.counts["frames"] > 0:  # what was recorded is kept, unjudged
                path = writer.finish(counts={"ended_by_fault": f"{type(fault).__name__}: {fault}"})
                log(f"[record] a device fault ended the episode; its {writer.counts['frames']} frames are "
                    f"kept in {path.name} (unjudged): {fault}")  # fmt: skip
            else:
                writer.discard()
            raise
        finally:
            rig.hold("between episodes")
            control.recording = False
            if owned:
                source.stop()
            source.state.remove_listener(listener)
        if stopped and stopped[-1] is Command.QUIT:
            writer.discard()
            log("[record] quit: the episode in progress was discarded")
            break
        if control.auto:
            decision = Command.KEEP
        else:
            done = stats.ticks / rig.fps
            judge = "" if rig.task_outcome() is not None else " [s] keep as success [f] keep as failure"
            log(f"[record] stopped after {done:.1f} s: [k] keep{judge} [d] discard [r] re-record [q] quit")
            decision = _wait_for(control, KEEPS + (Command.DISCARD, Command.RERECORD, Command.QUIT))
        if decision not in KEEPS:
            writer.discard()
            log(f"[record] {decision.value}: episode discarded")
            if decision is Command.QUIT:
                break
            immediate = decision is Command.RERECORD
            continue
        outcome = rig.task_outcome()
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
                "rejected_commands": rig.filter.counts["rejected"],
            },
        )
        wall = time.perf_counter() - t_start
        dropped = writer.counts["dropped_frames"]
        res = EpisodeResult(
            path,
            stats.ticks,
            wall,
            stats.ticks / wall,
            success,
            reached,
            dropped,
            stats.arm_hold_ticks,
        )
        log(f"[record] kept {path.name}: {res.frames} frames, success={res.success}, stages={reached}")
        kept.append(res)
    return kept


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
