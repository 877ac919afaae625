"""``lima-teleop``: record sessions, inspect, recover, collect, replay and export episodes, check a rig,
and the operator link. A thin argparse wrapper: each command is a library or ``workflows`` function.

lima-teleop record --rig sim --task stack_cup --operator scripted|replay:PATH --episodes N --out DIR
lima-teleop inspect PATH|DIR
lima-teleop recover DIR
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workflows.cli_errors import run_command
from workflows.record_session import RecordConfig, record_session, tracker_serials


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
        record_session(RecordConfig.from_namespace(a))
        return 0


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


def _cmd_link_send(a: argparse.Namespace) -> int:
    from teleop.device_station import DeviceStation
    from teleop.link_sender import stream
    from teleop.sources import ScriptedOperator
    from teleop.station_link import StationLinkSender, load_key
    from teleop.synthetic_operator import operator_motion

    host, _, port = a.to.rpartition(":")
    if not host or not port.isdigit():
        print(f"error: --to must be HOST:PORT, got {a.to!r}", file=sys.stderr)
        return 2
    if a.operator == "live":
        serials = tracker_serials(a.left_serial, a.right_serial)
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
    _add_record(sub)
    _add_inspect(sub)
    _add_recover(sub)
    _add_collect(sub)
    _add_replay(sub)
    _add_export(sub)
    _add_doctor(sub)
    _add_link_send(sub)
    _add_link_keygen(sub)
    return p


def _add_record(sub) -> None:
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
        "--disturbances", default="none",
        help="scripted expert: none, human (tremor, delay, glove noise, re-grasps, aim errors, pace) or "
        "human-loose (human, and cups lowered a few mm off the other's axis, let go where they catch)",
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
    r.add_argument(
        "--render-workers", type=int, default=None, metavar="N",
        help="sim: render the cameras in N worker processes, beside the control loop (default: 2 on a "
        "machine with 2 or more cores, else 0 = in the loop); the images are the same either way",
    )  # fmt: skip
    r.add_argument("--flush-interval", type=float, default=1.0, help="seconds between flushes to disk")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument(
        "--auto", action="store_true",
        help="no keyboard: start each episode at once, record --seconds, keep (default without a terminal)",
    )  # fmt: skip
    r.add_argument(
        "--realtime", action="store_true",
        help="pace a scripted operator or a replay with the host clock, as a lab session runs (a soak); "
        "live devices, the link and the real rig always run in real time",
    )  # fmt: skip
    r.add_argument(
        "--dashboard", action="store_true",
        help="drive and watch the session from the browser dashboard (its buttons replace the keyboard)",
    )  # fmt: skip
    r.add_argument("--host", default="127.0.0.1", help="--dashboard: address to bind (default loopback)")
    r.add_argument("--port", type=int, default=8080, help="--dashboard: port")


def _add_inspect(sub) -> None:
    i = sub.add_parser("inspect", help="validate episode files and print a summary")
    i.add_argument("path", type=Path)


def _add_recover(sub) -> None:
    c = sub.add_parser("recover", help="finalize episodes left partial by a crash")
    c.add_argument("dir", type=Path)


def _add_collect(sub) -> None:
    co = sub.add_parser("collect", help="hard-link the episodes of several folders into one training folder")
    co.add_argument("sources", type=Path, nargs="+", help="episode folders or files, in order")
    co.add_argument("--out", type=Path, required=True, help="a new folder")
    co.add_argument("--successful-only", action="store_true", help="leave out episodes with success=False")


def _add_replay(sub) -> None:
    rp = sub.add_parser("replay", help="play an episode's actions on the simulated rig and compare states")
    rp.add_argument("path", type=Path)
    rp.add_argument("--rig", default="sim", choices=["sim"])


def _add_export(sub) -> None:
    ex = sub.add_parser("export", help="export episodes to a LeRobotDataset (LeRobot's own writer)")
    ex.add_argument("dir", type=Path, help="folder of episodes (or one episode file)")
    ex.add_argument("--format", default="lerobot")
    ex.add_argument("--out", type=Path, required=True)
    ex.add_argument("--repo-id", default="local/lima")
    ex.add_argument("--vcodec", default="h264", help="video codec (LeRobot's default: libsvtav1)")


def _add_doctor(sub) -> None:
    dr = sub.add_parser("doctor", help="check a real-rig file and each device it names")
    dr.add_argument("rig_file", type=Path)
    dr.add_argument("--timeout", type=float, default=1.0, help="seconds per network check")


def _add_link_send(sub) -> None:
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


def _add_link_keygen(sub) -> None:
    kg = sub.add_parser("link-keygen", help="write a new 32-byte operator-link signing key")
    kg.add_argument("path", type=Path)


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    commands = {"record": _cmd_record, "inspect": _cmd_inspect, "recover": _cmd_recover,
                "collect": _cmd_collect, "replay": _cmd_replay, "export": _cmd_export, "doctor": _cmd_doctor,
                "link-send": _cmd_link_send, "link-keygen": _cmd_link_keygen}  # fmt: skip
    return run_command(commands[a.command], a)


if __name__ == "__main__":  # python -m workflows.teleop_cli (torchrun needs a module)
    sys.exit(main())
