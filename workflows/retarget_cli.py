"""``lima-retarget``: per-operator calibration and retargeting checks.

    lima-retarget calibrate --recording CAL.jsonl --operator NAME --out PROFILE.json
    lima-retarget calibrate --live --trackers openvr --left-serial LHR-1 --right-serial LHR-2 \\
                            --operator NAME --out PROFILE.json [--save-recording CAL.jsonl]
    lima-retarget check RECORDING.jsonl [--profile PROFILE.json] [--json REPORT.json]

The calibration math (``retarget.calibration``) knows no devices; this wiring sits in the application
layer because live calibration needs the device drivers (``teleop``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from retarget.calibration import POSE_NAMES, POSES, Calibrator
from retarget.check import check_frames
from retarget.operator_frame import SIDES
from retarget.profile import CalibrationProfile, ProfileError
from retarget.retargeter import RetargetConfig, Retargeter
from robots.rig_description import home_configuration
from teleop.operator_stream import StreamSample, StreamWriter, read_stream
from teleop.sources import frames_from_recording
from workflows.cli_errors import run_command


def calibrator_from_recording(path: Path, operator: str) -> Calibrator:
    """Segments between ``marker`` samples labelled ``pose:<name>`` and the next marker."""
    _, samples = read_stream(path)
    cal = Calibrator(operator)
    current: str | None = None
    buf: dict[tuple[str, str], list[np.ndarray]] = {}

    def flush() -> None:
        if current is None:
            return
        for side in SIDES:
            g, w = buf.get(("glove", side)), buf.get(("wrist", side))
            cal.add(current, side, None if not g else np.deg2rad(np.stack(g)), None if not w else np.stack(w))

    for s in samples:
        if s.kind == "marker":
            flush()
            buf = {}
            label = s.label or ""
            current = label.split(":", 1)[1] if label.startswith("pose:") else None
            if current is not None and current not in POSE_NAMES:
                raise ProfileError(f"{path}: unknown calibration pose marker {label!r}")
        elif current is not None and s.valid and s.kind in ("glove", "wrist"):
            value = s.angles_deg if s.kind == "glove" else s.pose
            buf.setdefault((s.kind, s.side), []).append(value)  # type: ignore[arg-type]
    flush()
    missing = [p for p in POSE_NAMES[:3] if p not in cal.glove]
    if missing:
        raise ProfileError(
            f"{path}: the recording has no samples for poses {missing} (markers 'pose:<name>')"
        )
    return cal


def _live_calibrator(args: argparse.Namespace) -> Calibrator:
    from teleop.manus_receiver import ManusGloveReceiver
    from teleop.operator_state import OperatorState
    from teleop.vive import OpenVRTrackerSource, SurviveTrackerSource

    state = OperatorState()
    serials = {args.left_serial: "left", args.right_serial: "right"}
    trackers = (OpenVRTrackerSource if args.trackers == "openvr" else SurviveTrackerSource)(serials, state)
    gloves = ManusGloveReceiver(state, args.glove_host, args.glove_port)
    cal = Calibrator(args.operator)
    writer = StreamWriter(args.save_recording, operator=args.operator) if args.save_recording else None
    t_start = time.monotonic_ns()
    with trackers, gloves:
        for pose, prompt in POSES:
            print(f"\n[{pose}] {prompt}")
            if not args.no_wait:
                input("  press Enter when holding the pose...")
            if writer:
                writer.write(StreamSample(time.monotonic_ns() - t_start, "marker", label=f"pose:{pose}"))
            g = {s: [] for s in SIDES}
            w = {s: [] for s in SIDES}
            t_end = time.monotonic() + args.seconds
            while time.monotonic() < t_end:
                f = state.snapshot()
                for s in SIDES:
                    if f.glove_valid[s] and f.glove[s] is not None:
                        g[s].append(f.glove[s])
                        if writer:
                            deg = np.rad2deg(f.glove[s])
                            writer.write(StreamSample(f.glove_t_ns[s] - t_start, "glove", s, angles_deg=deg))
                    if f.wrist_valid[s] and f.wrist_pose[s] is not None:
                        w[s].append(f.wrist_pose[s])
                        if writer:
                            writer.write(
                                StreamSample(f.wrist_t_ns[s] - t_start, "wrist", s, pose=f.wrist_pose[s])
                            )
                time.sleep(1 / 60)
            for s in SIDES:
                cal.add(pose, s, np.array(g[s]) if g[s] else None, np.array(w[s]) if w[s] else None)
            n_g, n_w = sum(len(v) for v in g.values()), sum(len(v) for v in w.values())
            print(f"  recorded {n_g} glove and {n_w} wrist samples")
    if writer:
        writer.write(StreamSample(time.monotonic_ns() - t_start, "marker", label="end"))
        writer.close()
    return cal


def cmd_calibrate(args: argparse.Namespace) -> int:
    if args.recording is None and not args.live:
        print("error: give --recording FILE or --live", file=sys.stderr)
        return 2
    cal = _live_calibrator(args) if args.live else calibrator_from_recording(args.recording, args.operator)
    profile = cal.compute(source=str(args.recording) if args.recording else "live")
    profile.save(args.out)
    print(f"saved profile for {args.operator!r} to {args.out} ({cal.summary()})")
    if profile.pinch_poses:
        print(f"pinch poses calibrated for: {', '.join(profile.pinch_poses)}")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    profile = CalibrationProfile.load(args.profile) if args.profile else CalibrationProfile.default()
    retargeter = Retargeter(profile, RetargetConfig(fps=args.fps))
    report = check_frames(retargeter, frames_from_recording(args.recording, args.fps), home_configuration())
    print(report.format())
    if args.json:
        Path(args.json).write_text(json.dumps(report.to_json(), indent=2) + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lima-retarget", description="Calibrate operators and check retargeting."
    )
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("calibrate", help="guided per-operator calibration -> a versioned profile")
    c.add_argument("--operator", required=True, help="operator name stored in the profile")
    c.add_argument("--out", type=Path, required=True, help="profile JSON to write")
    c.add_argument("--recording", type=Path, help="calibrate from a recorded stream with pose markers")
    c.add_argument("--live", action="store_true", help="calibrate from live trackers and gloves")
    c.add_argument("--trackers", choices=["openvr", "survive"], default="openvr")
    c.add_argument("--left-serial", default="", help="serial of the left wrist tracker")
    c.add_argument("--right-serial", default="", help="serial of the right wrist tracker")
    c.add_argument("--glove-host", default="127.0.0.1")
    c.add_argument("--glove-port", type=int, default=9760)
    c.add_argument("--seconds", type=float, default=3.0, help="seconds to hold each pose")
    c.add_argument("--no-wait", action="store_true", help="do not wait for Enter between poses")
    c.add_argument("--save-recording", type=Path, help="also write the live session as a recording")
    k = sub.add_parser("check", help="replay a recording through the retargeter and report")
    k.add_argument("recording", type=Path)
    k.add_argument("--profile", type=Path, help="calibration profile (default: the built-in defaults)")
    k.add_argument("--fps", type=float, default=30.0)
    k.add_argument("--json", type=Path, help="also write the report as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command(cmd_calibrate if args.command == "calibrate" else cmd_check, args)


if __name__ == "__main__":  # python -m workflows.retarget_cli (torchrun needs a module)
    sys.exit(main())
