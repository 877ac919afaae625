"""A recording session assembled from one config: the rig, the operator source, the session control
and the recorder, as ``lima-teleop record`` runs it.

:func:`record_session` is the whole command as a Python function; the CLI only turns its arguments into
a :class:`RecordConfig`. The pieces it wires are the libraries' own: ``robots`` (the rig), ``teleop``
(operator sources, the loop, sessions), ``recorder`` and, with ``dashboard``, the browser UI.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from robots.errors import ConfigError

__all__ = ["RecordConfig", "record_session", "tracker_serials"]

OPERATORS = "scripted, replay:PATH, live or link"


@dataclass(frozen=True)
class RecordConfig:
    """``lima-teleop record``'s options, with its defaults (``--help`` says what each does)."""

    out: Path
    rig: str = "sim"  # sim | real
    rig_file: Path | None = None  # real: the YAML rig file (docs/rig_file.md)
    task: str = "stack_cup"  # sim: the scene; real: what is recorded
    operator: str = "scripted"  # scripted | replay:PATH | live | link
    trackers: str = "openvr"
    left_serial: str = ""
    right_serial: str = ""
    glove_host: str = "127.0.0.1"
    glove_port: int = 9760
    clutch: str = "key"  # key | always
    episodes: int = 1
    loop_nice: int | None = None
    retarget_on: str = "auto"  # auto | tick | sample
    seconds: float = 25.0
    disturbances: str = "none"  # a preset of teleop.experts.Disturbances.named
    dart_noise: float = 0.0
    dart_hand_noise: float = 0.0
    dart_tau: float = 0.5
    fps: float = 30.0
    profile: Path | None = None
    image_size: int = 224
    flush_interval: float = 1.0
    seed: int = 0
    auto: bool = False  # no keyboard even with a terminal
    realtime: bool = False  # pace a scripted operator or a replay with the host clock
    render_workers: int | None = None  # sim: camera render processes; None: 2 with 2+ cores, else 0
    dashboard: bool = False
    host: str = "127.0.0.1"
    port: int = 8080

    def __post_init__(self) -> None:
        if self.rig not in ("sim", "real"):
            raise ConfigError(f"RecordConfig.rig = {self.rig!r}: expected 'sim' or 'real'")
        if self.rig == "real" and not self.rig_file:
            raise ConfigError("--rig real needs --rig-file RIGFILE (see docs/rig_file.md)")
        if self.rig == "real" and self.operator == "scripted":
            raise ConfigError(
                "the scripted experts drive the simulated rig only; on hardware use --operator link or live"
            )
        if not (self.operator in ("scripted", "live", "link") or self.operator.startswith("replay:")):
            raise ConfigError(f"--operator must be {OPERATORS}")
        if self.dashboard and self.dart_noise:
            raise ConfigError("--dart-noise is for scripted recording without the dashboard")
        if self.disturbances != "none":
            from teleop.experts import Disturbances

            Disturbances.named(self.disturbances)  # an unknown name fails here, before anything starts

    @classmethod
    def from_namespace(cls, args) -> RecordConfig:
        """The config of parsed ``lima-teleop record`` arguments (their names are the fields')."""
        return cls(
            **{f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if hasattr(args, f.name)}
        )

    @property
    def realtime_operator(self) -> bool:
        """Live devices, the link and the real rig run on the host clock; anything else when asked."""
        return self.realtime or self.operator in ("live", "link") or self.rig == "real"


def tracker_serials(left: str, right: str) -> dict[str, str]:
    """The tracker sources' serial -> side map from the two wrist trackers' serials."""
    if not left or not right:
        raise ConfigError("live trackers need --left-serial and --right-serial (the wrist trackers' serials)")
    if left == right:
        raise ConfigError(f"--left-serial and --right-serial are the same tracker ({left!r})")
    return {left: "left", right: "right"}


def _instruction(config: RecordConfig) -> Callable[[], str] | None:
    """Hardware: the language instruction written to each episode (the registered task's, else the
    name as given); the simulated rig's task sets its own."""
    if config.rig != "real":
        return None
    from robots.tasks import make_task, task_names

    name = config.task
    text = make_task(name).instruction if name in task_names() else name.replace("_", " ")
    return lambda: text


class _Session:
    """The rig and the session-long sources, opened lazily and closed when the session ends."""

    def __init__(self, config: RecordConfig):
        self.config = config
        self.opened: dict = {}  # the rig, once open: the operator link's watchdog holds and stops it

    def open_rig(self):
        c = self.config
        if c.rig == "real":
            from robots.real_rig import open_rig as open_real_rig

            self.opened["rig"] = open_real_rig(c.rig_file)
        else:
            from robots.sim_rig import SimRig, SimRigConfig

            size = (c.image_size, c.image_size)
            workers = c.render_workers
            if workers is None:  # off the loop's core: late ticks 193 -> 1 a 13 s episode at 224 px
                workers = 2 if len(os.sched_getaffinity(0)) >= 2 else 0
            self.opened["rig"] = SimRig(
                SimRigConfig(fps=c.fps, task=c.task, image_size=size, render_workers=workers)
            )
        return self.opened["rig"]

    @contextlib.contextmanager
    def closing(self, key: str):
        """Stop the session-long source ``opened[key]`` (if one was made) when the session ends."""
        try:
            yield
        finally:
            source = self.opened.pop(key, None)
            if source is not None:
                source.stop()


def _source_factory(config: RecordConfig, session: _Session, profile):
    """``make(i)``: the operator source of episode i, and the calibration profile the session uses
    (a scripted expert and the retargeter must share one)."""
    op = config.operator
    if op == "link":
        from teleop.link_source import link_receiver_from_rig_file

        def make(i):  # one receiver for the whole session, started with its first episode
            if "link" not in session.opened:
                session.opened["link"] = link_receiver_from_rig_file(
                    config.rig_file, session.opened["rig"]
                ).start()
            return session.opened["link"]

        return make, profile
    if op == "scripted":
        return _scripted_factory(config, session, profile)
    if op.startswith("replay:"):
        from teleop.sources import ReplayOperator

        path = Path(op.split(":", 1)[1])
        return (lambda i: ReplayOperator(path)), profile
    from teleop.device_station import DeviceStation  # live: trackers and gloves read on this host

    serials = tracker_serials(config.left_serial, config.right_serial)

    def make_station(i):
        station = DeviceStation(
            config.trackers, serials, glove_host=config.glove_host, glove_port=config.glove_port,
            engaged=True if config.clutch == "always" else None,
        )  # fmt: skip
        session.opened["station"] = station  # the clutch key engages the episode's station
        return station

    return make_station, profile


def _scripted_factory(config: RecordConfig, session: _Session, profile):
    """The task's expert through the teleop path, or synthetic free motion for a task without one."""
    from retarget.profile import CalibrationProfile
    from teleop.experts import Disturbances, ExpertOperator, expert_tasks, make_expert

    if config.task not in expert_tasks():
        from teleop.sources import ScriptedOperator
        from teleop.synthetic_operator import operator_motion

        def free(i):
            return ScriptedOperator(
                lambda s, t: operator_motion(s, t)[0], lambda s, t: operator_motion(s, t)[1]
            )

        return free, profile
    disturbances = Disturbances.named(config.disturbances)
    profile = profile or CalibrationProfile.default("scripted")

    def make(i):
        expert = make_expert(
            config.task,
            session.opened["rig"],
            profile=profile,
            disturbances=disturbances,
            seed=config.seed + i,
        )
        return ExpertOperator(expert)

    return make, profile


def _retarget_on(config: RecordConfig, realtime: bool, live: bool | None = None) -> str:
    """Tick- or sample-driven retargeting; ``auto`` picks sample for ``live`` sessions (default: any
    real-time one). Sample-driven needs a real-time session, and DART noise a tick-driven one."""
    live = realtime if live is None else live
    on = config.retarget_on if config.retarget_on != "auto" else ("sample" if live else "tick")
    if on == "sample" and not realtime:
        raise ConfigError(
            "--retarget-on sample needs a real-time session (live devices, the link or the real rig)"
        )
    if config.dart_noise and on == "sample":
        raise ConfigError("--dart-noise is added per tick; it needs --retarget-on tick")
    return on


def _with_dashboard(config: RecordConfig, session: _Session, make, profile) -> list:
    from dashboard.config import DashboardConfig
    from recorder.episode_writer import RecorderConfig
    from workflows.dashboard_session import record_with_dashboard

    dash = DashboardConfig(host=config.host, port=config.port)
    # a dashboard session runs in real time; auto retargets per sample for live devices only
    on = _retarget_on(config, realtime=True, live=config.realtime_operator)
    with session.open_rig() as rig, session.closing("link"):
        return record_with_dashboard(
            rig, make, config.out, config.episodes, config.seconds, config=dash, profile=profile,
            operator=config.operator, recorder=RecorderConfig(flush_interval_s=config.flush_interval),
            seed=config.seed, retarget_on=on, task=config.task if config.rig == "real" else None,
        )  # fmt: skip


def _control(config: RecordConfig, session: _Session, interactive: bool):
    """The keyboard (with the clutch key for live devices) or automatic episode control."""
    from teleop.session_control import AutoControl, KeyboardControl

    if config.operator == "live" and config.clutch == "key" and not interactive:
        raise ConfigError(
            "--clutch key needs a terminal (or a pedal typing into it); without one use --clutch always"
        )
    control = KeyboardControl() if interactive else AutoControl()
    if config.operator == "live" and config.clutch == "key":

        def clutch() -> None:
            station = session.opened.get("station")
            if station is not None:
                print(f"[record] clutch {'engaged' if station.toggle_engaged() else 'released'}", flush=True)

        control.bind("c", clutch)
    return control


def record_session(config: RecordConfig, interactive: bool | None = None) -> list:
    """Record ``config.episodes`` episodes into ``config.out``; returns the kept episodes' results.
    ``interactive``: keyboard control (default: when stdin is a terminal and not ``config.auto``)."""
    from recorder.episode_writer import RecorderConfig
    from retarget.profile import CalibrationProfile
    from teleop.recording import record_episodes

    session = _Session(config)
    profile = CalibrationProfile.load(config.profile) if config.profile else None
    make, profile = _source_factory(config, session, profile)
    if config.dashboard:
        return _with_dashboard(config, session, make, profile)
    if interactive is None:
        interactive = not config.auto and sys.stdin.isatty()
    realtime = interactive or config.realtime_operator
    retarget_on = _retarget_on(config, realtime)
    command_noise = None
    if config.dart_noise:
        from teleop.command_noise import CommandNoise

        command_noise = CommandNoise(
            arm_rad=config.dart_noise, hand_rad=config.dart_hand_noise, tau_s=config.dart_tau
        )
    control = _control(config, session, interactive)
    try:
        with session.open_rig() as rig, session.closing("link"):
            return record_episodes(
                rig, make, config.out, config.episodes, config.seconds, profile=profile,
                operator=config.operator, recorder=RecorderConfig(flush_interval_s=config.flush_interval),
                seed=config.seed, control=control, realtime=realtime, retarget_on=retarget_on,
                command_noise=command_noise, task=config.task if config.rig == "real" else None,
                instruction=_instruction(config),
            )  # fmt: skip
    finally:
        control.close()
