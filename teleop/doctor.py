"""``lima-teleop doctor RIGFILE``: check a rig file and every device it names, and say what is missing.

Checks, each reported as ok / MISSING / FAIL with the reason: the file itself; the Python libraries
(ur-rtde, pyrealsense2, python-can, the hand SDK); each UR controller's RTDE port (TCP 30004) reachable;
each camera serial connected; each CAN channel openable; the link key readable. Nothing moves.
"""

from __future__ import annotations

import importlib
import socket
from dataclasses import dataclass
from pathlib import Path

RTDE_PORT = 30004


@dataclass(frozen=True)
class Check:
    what: str
    status: str  # ok | MISSING | FAIL
    detail: str = ""

    def format(self) -> str:
        return f"[{self.status:>7}] {self.what}" + (f": {self.detail}" if self.detail else "")


def _module(name: str, what: str) -> Check:
    try:
        importlib.import_module(name)
        return Check(what, "ok", f"module {name} imports")
    except ImportError as exc:
        return Check(what, "MISSING", f"module {name}: {exc} (pip install 'lima-toolkit[hardware]')")


def _tcp(ip: str, port: int, timeout: float) -> str | None:
    try:
        with socket.create_connection((ip, port), timeout=timeout):
            return None
    except OSError as exc:
        return str(exc)


def run_doctor(path: str | Path, timeout_s: float = 1.0) -> list[Check]:
    from robots.rig_file import load_rig_file

    try:
        rf = load_rig_file(path)
    except ValueError as exc:
        return [Check(f"rig file {path}", "FAIL", str(exc))]
    out = [Check(f"rig file {path}", "ok", f"{len(rf.arms)} arms, {len(rf.hands)} hands")]
    if rf.arms:
        out.append(lib := _module("rtde_control", "ur-rtde"))
        for side, a in rf.arms.items():
            err = _tcp(a.ip, RTDE_PORT, timeout_s)
            out.append(
                Check(f"{side} arm RTDE at {a.ip}:{RTDE_PORT}", "ok" if err is None else "FAIL", err or "")
            )
    for side, h in rf.hands.items():
        if h.driver == "sharpa_sdk":
            out.append(_module(h.sdk_module, f"{side} hand SDK"))
        else:
            try:
                import can

                bus = can.Bus(interface=h.interface, channel=h.channel, bitrate=h.bitrate)
                state = getattr(bus, "state", None)
                bus.shutdown()
                out.append(Check(f"{side} hand CAN {h.interface}:{h.channel}", "ok", f"bus state {state}"))
            except Exception as exc:  # python-can raises interface-specific errors
                out.append(Check(f"{side} hand CAN {h.interface}:{h.channel}", "FAIL", str(exc)))
    if rf.cameras is not None:
        out.append(lib := _module("pyrealsense2", "pyrealsense2"))
        if lib.status == "ok":
            import pyrealsense2 as rs

            found = {d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()}
            for name, serial in rf.cameras.serials.items():
                ok = serial in found
                out.append(Check(f"camera {name} ({serial})", "ok" if ok else "MISSING",
                                 "" if ok else f"connected: {sorted(found) or 'none'}"))  # fmt: skip
    if rf.link is not None:
        from teleop.station_link import LinkKeyError, load_key

        try:
            load_key(rf.resolve(rf.link.key_file))
            out.append(Check("operator link key", "ok", str(rf.resolve(rf.link.key_file))))
        except LinkKeyError as exc:
            out.append(Check("operator link key", "MISSING", str(exc)))
    return out
