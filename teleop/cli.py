"""``lima-teleop``: record sessions, inspect and recover episodes. Thin wiring over the library.

lima-teleop record --rig sim --task stack_cup --operator scripted|replay:PATH --episodes N --out DIR
lima-teleop inspect PATH|DIR
lima-teleop recover DIR
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

PENDING: dict[str, str] = {}


def _expert_tasks() -> list[str]:
    from teleop.experts import expert_tasks

    return expert_tasks()


def _cmd_record(a: argparse.Namespace) -> int:
    from teleop.thread_priority import loop_priority

    # before the rig opens (its renderer's threads follow), and restored when the session ends
    with loop_priority(a.loop_nice) as msg:
        if a.loop_nice is not None:
            print(f"[record] loop priority: {msg}")
        elif a.dashboard:
            print("[record] tip: with browsers on this machine, --loop-nice -10 keeps the loop ahead of them")
        return _record(a)


def _record(a: argparse.Namespace) -> int:
    from recorder.episode_writer import RecorderConfig
    from retarget.profile import CalibrationProfile
    from robots.sim_rig import SimRig, SimRigConfig
    from teleop.recording import record_episodes
    from teleop.sources import ReplayOperator, ScriptedOperator
    from teleop.synthetic_operator import operator_motion

    if a.rig == "real" and not a.rig_file:
        print("error: --rig real needs --rig-file RIGFILE (see docs/rig_file.md)", file=sys.stderr)
        return 2
    if a.rig == "real" and a.operator == "scripted":
        print("error: the scripted experts drive the simulated rig only; on hardware use --operator "
              "link or live", file=sys.stderr)  # fmt: skip
        return 2
    task = a.task if a.rig == "real" else None  # hardware: what is recorded, written to each episode
    instruction = None
    if task is not None:  # the language instruction: the registered task's, else the name as given
        from robots.tasks import make_task, task_names

        text = make_task(task).instruction if task in task_names() else task.replace("_", " ")
        instruction = lambda: text  # noqa: E731
    profile = CalibrationProfile.load(a.profile) if a.profile else None
    opened: dict = {}  # the rig, once open: the operator link's watchdog holds and stops it

    def open_rig():
        if a.rig == "real":
            from robots.real_rig import open_rig as open_real_rig

            opened["rig"] = open_real_rig(a.rig_file)
        else:
            size = (a.image_size, a.image_size)
            opened["rig"] = SimRig(SimRigConfig(fps=a.fps, task=a.task, image_size=size))
        return opened["rig"]

    if a.operator == "link":
        from teleop.link_source import link_receiver_from_rig_file

        def make(i):  # one receiver for the whole session, started with its first episode
            if "link" not in opened:
                opened["link"] = link_receiver_from_rig_file(a.rig_file, opened["rig"]).start()
            return opened["link"]

    elif a.operator == "scripted" and a.task in _expert_tasks():
        from teleop.experts import Disturbances, ExpertOperator, make_expert

        disturbances = Disturbances.human() if a.disturbances == "human" else None
        if profile is None:  # the expert and the retargeter must share one calibration
            profile = CalibrationProfile.default("scripted")

        def make(i):
            expert = make_expert(
                a.task, opened["rig"], profile=profile, disturbances=disturbances, seed=a.seed + i
            )
            return ExpertOperator(expert)

    elif a.operator == "scripted":  # no expert for this task (or no task): synthetic free motion

        def make(i):
            return ScriptedOperator(
                lambda s, t: operator_motion(s, t)[0], lambda s, t: operator_motion(s, t)[1]
            )

    elif a.operator.startswith("replay:"):
        path = Path(a.operator.split(":", 1)[1])

        def make(i):
            return ReplayOperator(path)

    elif a.operator == "live":  # the trackers and gloves read in-process on this host
        from teleop.sources import DeviceStation

        try:
            serials = tracker_serials(a.left_serial, a.right_serial)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2

        def make(i):
            station = DeviceStation(
                a.trackers, serials, glove_host=a.glove_host, glove_port=a.glove_port,
                engaged=True if a.clutch == "always" else None,
            )  # fmt: skip
            opened["station"] = station  # the clutch key engages the episode's station
            return station

    else:
        print("error: --operator must be scripted, replay:PATH, live or link", file=sys.stderr)
        return 2
    from teleop.session_control import AutoControl, KeyboardControl

    if a.dashboard and a.dart_noise:
        print("error: --dart-noise is for scripted recording without the dashboard", file=sys.stderr)
        return 2
    if a.dashboard:  # CLI wiring: the dashboard package sits above teleop, so it is imported only here
        from dashboard.config import DashboardConfig
        from dashboard.session import record_with_dashboard

        config = DashboardConfig(host=a.host, port=a.port)
        live = a.operator in ("live", "link") or a.rig == "real"  # a dashboard session runs in real time
        on = a.retarget_on if a.retarget_on != "auto" else ("sample" if live else "tick")
        with open_rig() as rig, _closing(opened, "link"):
            record_with_dashboard(
                rig, make, a.out, a.episodes, a.seconds, config=config, profile=profile, operator=a.operator,
                recorder=RecorderConfig(flush_interval_s=a.flush_interval), seed=a.seed, retarget_on=on,
                task=task,
            )  # fmt: skip
        return 0
    interactive = not a.auto and sys.stdin.isatty()
    # live devices and the real rig run on the host clock
    realtime = interactive or a.operator in ("live", "link") or a.rig == "real"
    retarget_on = a.retarget_on if a.retarget_on != "auto" else ("sample" if realtime else "tick")
    if retarget_on == "sample" and not realtime:
        raise SystemExit(
            "--retarget-on sample needs a real-time session (live devices, the link or the real rig)"
        )
    command_noise = None
    if a.dart_noise:
        from teleop.command_noise import CommandNoise

        if retarget_on == "sample":
            raise SystemExit("--dart-noise is added per tick; it needs --retarget-on tick")
        command_noise = CommandNoise(arm_rad=a.dart_noise, hand_rad=a.dart_hand_noise, tau_s=a.dart_tau)
    if a.operator == "live" and a.clutch == "key" and not interactive:
        print("error: --clutch key needs a terminal (or a pedal typing into it); without one use "
              "--clutch always", file=sys.stderr)  # fmt: skip
        return 2
    control = KeyboardControl() if interactive else AutoControl()
    if a.operator == "live" and a.clutch == "key":

        def clutch() -> None:
            station = opened.get("station")
            if station is not None:
                print(f"[record] clutch {'engaged' if station.toggle_engaged() else 'released'}", flush=True)

        control.bind("c", clutch)
    try:
        with open_rig() as rig, _closing(opened, "link"):
            record_episodes(
                rig, make, a.out, a.episodes, a.seconds, profile=profile, operator=a.operator,
                recorder=RecorderConfig(flush_interval_s=a.flush_interval), seed=a.seed, control=control,
                realtime=realtime, retarget_on=retarget_on, command_noise=command_noise, task=task,
                instruction=instruction,
            )  # fmt: skip
    finally:
        control.close()
    return 0


@contextlib.contextmanager
def _closing(opened: dict, key: str):
    """Stop the session-long source ``opened[key]`` (if one was made) when the session ends."""
    try:
        yield
    finally:
        source = opened.pop(key, None)
        if source is not None:
            source.stop()


def _cmd_inspect(a: argparse.Namespace) -> int:
    from recorder.episode_file import inspect_episode
    from recorder.errors import EpisodeFormatError

    paths = sorted(a.path.glob("episode_*.h5*")) if a.path.is_dir() else [a.path]
    if not paths:
        print(f"error: no episode files in {a.path}", file=sys.stderr)
        return 2
    bad = 0
    for p in paths:
        try:
            print(inspect_episode(p).format())
        except EpisodeFormatError as exc:
            bad += 1
            print(f"error: {exc}", file=sys.stderr)
    return 2 if bad else 0


def _cmd_recover(a: argparse.Namespace) -> int:
    from recorder.episode_file import recover_directory

    results = recover_directory(a.dir)
    if not results:
        print(f"no partial episodes in {a.dir}")
    for r in results:
        print(f"{Path(r.source).name}: {r.message}")
    return 0 if all(r.result for r in results) else 2


def _cmd_collect(a: argparse.Namespace) -> int:
    from recorder.episode_collection import collect_episodes

    print(collect_episodes(a.sources, a.out, successful_only=a.successful_only).format())
    return 0


def _cmd_replay(a: argparse.Namespace) -> int:
    from teleop.replay import replay_episode

    if a.rig != "sim":
        print("error: replay runs on the simulated rig only (--rig sim)", file=sys.stderr)
        return 2
    print(replay_episode(a.path).format())
    return 0


def _cmd_export(a: argparse.Namespace) -> int:
    from recorder.lerobot_export import export_lerobot

    if a.format != "lerobot":
        print(f"error: unknown export format {a.format!r} (supported: lerobot)", file=sys.stderr)
        return 2
    paths = sorted(a.dir.glob("episode_*.h5")) if a.dir.is_dir() else [a.dir]
    if not paths:
        print(f"error: no finished episodes in {a.dir}", file=sys.stderr)
        return 2
    out = export_lerobot(paths, a.out, repo_id=a.repo_id, vcodec=a.vcodec)
    print(f"wrote a LeRobotDataset with {len(paths)} episodes to {out}")
    return 0


def _cmd_doctor(a: argparse.Namespace) -> int:
    from teleop.doctor import run_doctor

    checks = run_doctor(a.rig_file, a.timeout)
    for c in checks:
        print(c.format())
    return 0 if all(c.status in ("ok", "WARN") for c in checks) else 2  # a warning is advice


def tracker_serials(left: str, right: str) -> dict[str, str]:
    """The tracker sources' serial -> side map from the two wrist trackers' serials."""
    if not left or not right:
        raise ValueError("live trackers need --left-serial and --right-serial (the wrist trackers' serials)")
    if left == right:
        raise ValueError(f"--left-serial and --right-serial are the same tracker ({left!r})")
    return {left: "left", right: "right"}


def _cmd_link_send(a: argparse.Namespace) -> int:
    from teleop.link_sender import stream
    from teleop.sources import DeviceStation, ScriptedOperator
    from teleop.station_link import StationLinkSender, load_key
    from teleop.synthetic_operator import operator_motion

    host, _, port = a.to.rpartition(":")
    if not host or not port.isdigit():
        print(f"error: --to must be HOST:PORT, got {a.to!r}", file=sys.stderr)
        return 2
    if a.operator == "live":
        try:
            serials = tracker_serials(a.left_serial, a.right_serial)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        source = DeviceStation(a.trackers, serials, glove_host=a.glove_host, glove_port=a.glove_port,
                               engaged=True if a.clutch == "always" else None)  # fmt: skip
    else:
        source = ScriptedOperator(
            lambda s, t: operator_motion(s, t)[0], lambda s, t: operator_motion(s, t)[1]
        )
    sender = StationLinkSender(load_key(a.key_file), (host, int(port)))
    keys = None
    if a.operator == "live" and a.clutch == "key":
        from teleop.session_control import KeyboardControl

        if not sys.stdin.isatty():
            print("error: --clutch key needs a terminal; without one use --clutch always", file=sys.stderr)
            return 2
        keys = KeyboardControl()
        keys.bind("c", lambda: print(f"clutch {'engaged' if source.toggle_engaged() else 'released'}"))
    try:
        with source:
            n = stream(source, sender, a.rate, duration_s=a.seconds)
    finally:
        sender.close()
        if keys is not None:
            keys.close()
    print(f"sent {n} operator frames to {a.to}")
    return 0


def _cmd_link_keygen(a: argparse.Namespace) -> int:
    from teleop.station_link import generate_key

    generate_key(a.path)
    print(f"wrote a new link key to {a.path}; copy it to the operator PC (keep it private)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lima-teleop", description="Teleoperate the rig and record demonstrations."
    )
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record", help="record teleoperated episodes")
    r.add_argument("--rig", default="sim", choices=["sim", "real"])
    r.add_argument("--rig-file", type=Path, help="real rig: the YAML rig file (docs/rig_file.md)")
    r.add_argument(
        "--task", default="stack_cup",
        help="sim: the task the scene sets up; real: what is recorded (written to each episode)",
    )  # fmt: skip
    r.add_argument("--operator", default="scripted", help="scripted | replay:PATH | live | link")
    r.add_argument(
        "--trackers", default="openvr", choices=["openvr", "survive"], help="live: tracker library"
    )
    r.add_argument("--left-serial", default="", help="live: serial of the left wrist tracker")
    r.add_argument("--right-serial", default="", help="live: serial of the right wrist tracker")
    r.add_argument(
        "--glove-host", default="127.0.0.1",
        help="live: the address this host receives the Manus bridge's datagrams on",
    )  # fmt: skip
    r.add_argument("--glove-port", type=int, default=9760, help="live: the Manus bridge's UDP port")
    r.add_argument(
        "--clutch", default="key", choices=["key", "always"],
        help="live: what engages the robot: key = the c key (or a USB pedal that types it) toggles it, "
        "disengaged at each episode's start; always = engaged throughout (a rig you are watching)",
    )  # fmt: skip
    r.add_argument("--episodes", type=int, default=1)
    r.add_argument(
        "--loop-nice", type=int, default=None, metavar="N",
        help="run the control loop (and its renderer's threads) at niceness N, e.g. -10: ahead of "
        "browsers on the same machine; negative values need CAP_SYS_NICE",
    )  # fmt: skip
    r.add_argument(
        "--retarget-on", default="auto", choices=["auto", "tick", "sample"],
        help="retarget once per tick, or every operator sample as it arrives (lower latency; real time "
        "only); auto: sample for live devices, the link and the real rig, tick otherwise",
    )  # fmt: skip
    r.add_argument(
        "--seconds", type=float, default=25.0,
        help="longest episode, s (a scripted expert or a replay ends its episode when it is done)",
    )  # fmt: skip
    r.add_argument(
        "--disturbances", choices=["none", "human"], default="none",
        help="scripted expert: add human-like tremor, delay, glove noise, re-grasps, aim errors, pace",
    )  # fmt: skip
    r.add_argument(
        "--dart-noise", type=float, default=0.0, metavar="RAD",
        help="DART: send each command plus correlated noise of this std on the arm joints (recorded per "
        "frame); the label stays the demonstrator's command, which corrects the drift",
    )  # fmt: skip
    r.add_argument("--dart-hand-noise", type=float, default=0.0, metavar="RAD", help="DART: on hand joints")
    r.add_argument(
        "--dart-tau", type=float, default=0.5, metavar="S", help="DART: the noise's correlation time"
    )
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--fps", type=float, default=30.0)
    r.add_argument("--profile", type=Path, help="operator calibration profile")
    r.add_argument("--image-size", type=int, default=224)
    r.add_argument("--flush-interval", type=float, default=1.0, help="seconds between flushes to disk")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument(
        "--auto", action="store_true",
        help="no keyboard: start each episode at once, record --seconds, keep (default without a terminal)",
    )  # fmt: skip
    r.add_argument(
        "--dashboard", action="store_true",
        help="drive and watch the session from the browser dashboard (its buttons replace the keyboard)",
    )  # fmt: skip
    r.add_argument("--host", default="127.0.0.1", help="--dashboard: address to bind (default loopback)")
    r.add_argument("--port", type=int, default=8080, help="--dashboard: port")
    i = sub.add_parser("inspect", help="validate episode files and print a summary")
    i.add_argument("path", type=Path)
    c = sub.add_parser("recover", help="finalize episodes left partial by a crash")
    c.add_argument("dir", type=Path)
    co = sub.add_parser("collect", help="hard-link the episodes of several folders into one training folder")
    co.add_argument("sources", type=Path, nargs="+", help="episode folders or files, in order")
    co.add_argument("--out", type=Path, required=True, help="a new folder")
    co.add_argument("--successful-only", action="store_true", help="leave out episodes with success=False")
    rp = sub.add_parser("replay", help="play an episode's actions on the simulated rig and compare states")
    rp.add_argument("path", type=Path)
    rp.add_argument("--rig", default="sim", choices=["sim"])
    ex = sub.add_parser("export", help="export episodes to a LeRobotDataset (LeRobot's own writer)")
    ex.add_argument("dir", type=Path, help="folder of episodes (or one episode file)")
    ex.add_argument("--format", default="lerobot")
    ex.add_argument("--out", type=Path, required=True)
    ex.add_argument("--repo-id", default="local/lima")
    ex.add_argument("--vcodec", default="h264", help="video codec (LeRobot's default: libsvtav1)")
    dr = sub.add_parser("doctor", help="check a real-rig file and each device it names")
    dr.add_argument("rig_file", type=Path)
    dr.add_argument("--timeout", type=float, default=1.0, help="seconds per network check")
    ls = sub.add_parser("link-send", help="operator PC: stream signed operator frames to the rig host")
    ls.add_argument("--to", required=True, help="HOST:PORT of the rig host's link")
    ls.add_argument("--key-file", type=Path, required=True)
    ls.add_argument("--operator", default="live", choices=["live", "scripted"])
    ls.add_argument("--rate", type=float, default=120.0, help="frames per second")
    ls.add_argument("--seconds", type=float, default=None, help="stop after this long (default: run)")
    ls.add_argument("--trackers", default="openvr", choices=["openvr", "survive"])
    ls.add_argument("--left-serial", default="")
    ls.add_argument("--right-serial", default="")
    ls.add_argument(
        "--glove-host", default="127.0.0.1", help="live: where the Manus bridge's datagrams arrive"
    )
    ls.add_argument("--glove-port", type=int, default=9760)
    ls.add_argument(
        "--clutch", default="key", choices=["key", "always"],
        help="live: key = the c key (or a pedal typing it) toggles engagement, starting disengaged; "
        "always = engaged throughout",
    )  # fmt: skip
    kg = sub.add_parser("link-keygen", help="write a new 32-byte operator-link signing key")
    kg.add_argument("path", type=Path)
    for name, what in PENDING.items():
        sub.add_parser(name, help=f"{what} (not yet available)")
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.command in PENDING:
        print(f"lima-teleop {a.command}: {PENDING[a.command]} is not implemented yet.", file=sys.stderr)
        return 2
    from recorder.errors import EpisodeFormatError, RecorderError
    from retarget.profile import ProfileError
    from robots.errors import UnknownTaskError
    from robots.hardware_errors import DeviceError, HardwareMissingError
    from teleop.operator_stream import StreamFormatError

    try:
        commands = {"record": _cmd_record, "inspect": _cmd_inspect, "recover": _cmd_recover,
                    "collect": _cmd_collect, "replay": _cmd_replay, "export": _cmd_export}  # fmt: skip
        commands |= {"doctor": _cmd_doctor, "link-send": _cmd_link_send, "link-keygen": _cmd_link_keygen}
        return commands[a.command](a)
    except (
        RecorderError,
        EpisodeFormatError,
        ProfileError,
        StreamFormatError,
        UnknownTaskError,
        ValueError,
        DeviceError,
        HardwareMissingError,
        FileExistsError,
        FileNotFoundError,
    ) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
