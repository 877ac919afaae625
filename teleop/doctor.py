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
    status: str  # ok | WARN (advice; the doctor still passes) | MISSING | FAIL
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


MIN_TXQUEUELEN = 64  # a hand's 22 set points back to back, plus room: SocketCAN's default is 10


def _ip_link_json(channel: str) -> str:
    import subprocess

    r = subprocess.run(["ip", "-json", "-details", "link", "show", channel], capture_output=True,
                       text=True, check=False, timeout=5)  # fmt: skip
    if r.returncode != 0:
        raise OSError(r.stderr.strip() or f"ip link show {channel} failed")
    return r.stdout


def socketcan_checks(
    side: str, channel: str, bitrate: int, sysfs: Path = Path("/sys/class/net"), ip_json=_ip_link_json
) -> list[Check]:
    """A SocketCAN interface as the hand needs it: up, at the rig file's bit rate, with a transmit queue
    that holds a whole hand command (``ip link set CH txqueuelen 64``); the kernel's, not python-can's."""
    name = f"{side} hand CAN {channel}"
    out = []
    try:
        qlen = int((sysfs / channel / "tx_queue_len").read_text())
    except (OSError, ValueError) as exc:
        return [Check(f"{name} interface", "MISSING", f"no such network interface ({exc})")]
    if qlen < MIN_TXQUEUELEN:
        out.append(Check(f"{name} txqueuelen", "WARN", f"{qlen} < {MIN_TXQUEUELEN}: sends will wait on a "
                         f"full queue (sudo ip link set {channel} txqueuelen {MIN_TXQUEUELEN})"))  # fmt: skip
    else:
        out.append(Check(f"{name} txqueuelen", "ok", str(qlen)))
    try:
        import json

        info = json.loads(ip_json(channel))[0]
        rate = int(info["linkinfo"]["info_data"]["bittiming"]["bitrate"])
        up = "UP" in info.get("flags", [])
    except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
        out.append(Check(f"{name} bitrate", "FAIL", f"cannot read it with ip -details link show: {exc}"))
        return out
    if rate != bitrate:
        out.append(Check(f"{name} bitrate", "FAIL", f"the interface runs {rate} bit/s, the rig file says "
                         f"{bitrate} (sudo ip link set {channel} type can bitrate {bitrate})"))  # fmt: skip
    else:
        out.append(Check(f"{name} bitrate", "ok", f"{rate} bit/s"))
    out.append(
        Check(f"{name} link", "ok" if up else "FAIL", "up" if up else f"down (sudo ip link set {channel} up)")
    )
    return out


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
            if h.interface == "socketcan":
                out += socketcan_checks(side, h.channel, h.bitrate)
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
