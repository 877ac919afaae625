"""``lima-teleop doctor RIGFILE``: check a rig file and every device it names, and say what is missing.

Checks, each reported as ok / MISSING / FAIL with the reason: the file itself; the Python libraries
(ur-rtde, pyrealsense2, python-can, the hand SDK); each UR controller answers the RTDE protocol-version
handshake on TCP 30004 (an open port alone proves little: proxies and other devices accept connections);
each camera serial connected; each CAN channel openable; the link key readable. Nothing moves.
"""

from __future__ import annotations

import importlib
import socket
import struct
from dataclasses import dataclass
from pathlib import Path

RTDE_PORT = 30004
RTDE_REQUEST_PROTOCOL_VERSION = 86  # RTDE command 'V'; payload: uint16 version; reply: uint8 accepted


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


def rtde_handshake(ip: str, port: int = RTDE_PORT, timeout: float = 1.0, version: int = 2) -> str | None:
    """None if a UR controller at ``ip:port`` accepts RTDE protocol ``version``, else what went wrong."""
    try:
        with socket.create_connection((ip, port), timeout=timeout) as sock:
            sock.settimeout(timeout)
            sock.sendall(struct.pack(">HBH", 5, RTDE_REQUEST_PROTOCOL_VERSION, version))
            reply = b""
            while len(reply) < 4:
                part = sock.recv(4 - len(reply))
                if not part:
                    return "the port closed without an RTDE reply (not a UR controller?)"
                reply += part
    except TimeoutError:
        return f"port open but no RTDE reply within {timeout:g} s (not a UR controller?)"
    except OSError as exc:
        return str(exc)
    size, kind, accepted = struct.unpack(">HBB", reply)
    if kind != RTDE_REQUEST_PROTOCOL_VERSION or size != 4:
        return f"unexpected RTDE reply (size {size}, type {kind}): not a UR controller?"
    return None if accepted else f"the controller refused RTDE protocol version {version}"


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
            err = rtde_handshake(a.ip, RTDE_PORT, timeout_s)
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
