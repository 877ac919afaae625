"""The operator-station link: operator frames from the operator's PC to the rig host over MAVLink 2 / UDP.

Security model: MAVLink 2 message signing with a shared 32-byte key. The receiver accepts only packets
whose SHA-256 signature (first 6 bytes, over key + packet) is right and whose 48-bit timestamp (10 us
units since 2015-01-01) is newer than the last one seen on that stream (link id, system, component):
unsigned, wrongly signed and replayed packets are rejected and counted. A new stream is accepted only
if its timestamp is at most a minute behind the receiver's clock, so an old capture cannot be replayed
after a restart either (a capture replayed within that minute of a restart can: MAVLink signing's own
limit).

Why the signature is checked here before pymavlink sees the packet: pymavlink's ``check_signature``
records a stream's timestamp *before* comparing signatures, so one forged packet with a far-future
timestamp would make every later genuine packet look replayed. Verifying first closes that hole; the
timestamp and replay check then stays pymavlink's.

Liveness: the sender's HEARTBEAT (10 Hz by default) feeds a watchdog. Without a valid heartbeat for
``hold_after_s`` the link calls ``on_hold`` (the rig freezes); for ``stop_after_s``, ``on_stop`` (the rig
stops and stays stopped until re-armed). Heartbeats coming back after a hold do not move the rig by
themselves: ``on_resume`` is called only once the operator has released the clutch and engaged it again
(the ``engaged`` flag of their frames goes false, then true), so the robot never lurches back toward a
hand that moved during the gap. A callback that raises cannot end the receiver: a failed hold or
resume escalates to ``on_stop``, a failed stop is counted, and the receiver keeps reading.
MAVLink sequence numbers reveal lost packets: gaps are counted per sender.

One MAVLink packet per datagram. UDP binds 127.0.0.1 unless the rig file names another address.
"""

from __future__ import annotations

import hmac
import os
import secrets
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from hashlib import sha256
from pathlib import Path

import numpy as np

from retarget.operator_frame import N_GLOVE, SIDES, OperatorFrame
from robots.errors import ConfigError
from teleop.errors import LinkKeyError
from teleop.mavlink_dialect import dialect
from teleop.operator_state import OperatorState
from teleop.sources import ThreadedSource

KEY_BYTES = 32
MAVLINK_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, the signing timestamp's origin
SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + signature (6)
FLAG_SIGNED = 0x01
FLAGS = {"wrist_left": 1, "wrist_right": 2, "glove_left": 4, "glove_right": 8, "engaged": 16}


def load_key(path: str | Path) -> bytes:
    """A key file holds 64 hex characters (what :func:`generate_key` writes) or 32 raw bytes."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise LinkKeyError(f"cannot read the link key {str(p)!r}: {exc}") from exc
    text = raw.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == KEY_BYTES:
        return raw
    raise LinkKeyError(f"link key {str(p)!r} must be {KEY_BYTES} bytes (or {2 * KEY_BYTES} hex characters)")


def generate_key(path: str | Path) -> bytes:
    """Write a new random key (hex, owner-readable only); copy the same file to the operator's PC."""
    key = secrets.token_bytes(KEY_BYTES)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    return key


def signing_timestamp(t_wall_s: float | None = None) -> int:
    """MAVLink 2 signing time: 10 us units since 2015-01-01."""
    return int(((time.time() if t_wall_s is None else t_wall_s) - MAVLINK_EPOCH_S) * 100_000)


def signature_problem(packet: bytes, key: bytes) -> str | None:
    """Why a datagram is not one correctly signed MAVLink 2 packet, or None when it is."""
    if len(packet) < 12 or packet[0] != 0xFD:
        return "malformed"
    if not packet[2] & FLAG_SIGNED:
        return "unsigned"
    if len(packet) != 10 + packet[1] + 2 + SIGNATURE_LEN:
        return "malformed"
    if not hmac.compare_digest(sha256(key + packet[:-6]).digest()[:6], packet[-6:]):
        return "bad_signature"
    return None


def encode_frame(mav, frame: OperatorFrame, t_ns: int):
    """The LIMA_OPERATOR_FRAME message of ``frame`` assembled at sender time ``t_ns``."""
    pose, glove, ages, flags = np.zeros(14), np.zeros(2 * N_GLOVE), [0, 0, 0, 0], 0
    for i, side in enumerate(SIDES):
        p = frame.wrist_pose.get(side)
        if p is not None:
            pose[7 * i : 7 * i + 7] = p
            ages[i] = max(0, min(2**32 - 1, (t_ns - frame.wrist_t_ns.get(side, t_ns)) // 1000))
            flags |= FLAGS[f"wrist_{side}"] if frame.wrist_valid.get(side) else 0
        g = frame.glove.get(side)
        if g is not None:
            glove[N_GLOVE * i : N_GLOVE * (i + 1)] = g
            ages[2 + i] = max(0, min(2**32 - 1, (t_ns - frame.glove_t_ns.get(side, t_ns)) // 1000))
            flags |= FLAGS[f"glove_{side}"] if frame.glove_valid.get(side) else 0
    flags |= FLAGS["engaged"] if frame.engaged else 0
    return mav.lima_operator_frame_encode(t_ns // 1000, ages, pose.tolist(), glove.tolist(), flags)


@dataclass
class LinkCounters:
    """Everything the receiver saw; rejected packets are counted by reason."""

    accepted: int = 0
    frames: int = 0
    heartbeats: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0  # correct signature, timestamp not newer than the stream's last (or too old)
    malformed: int = 0
    seq_gaps: int = 0  # packets missing according to MAVLink sequence numbers
    holds: int = 0
    stops: int = 0
    resumes: int = 0
    callback_errors: list[str] = field(default_factory=list)  # what a hold / resume / stop raised
    latency_ns: list[int] = field(default_factory=list)  # not filled unless measure_latency (benchmarks)


class LinkWatchdog:
    """OK -> HOLD after ``hold_after_s`` without a heartbeat -> STOP after ``stop_after_s`` (latched)."""

    def __init__(self, hold_after_s: float, stop_after_s: float, on_hold=None, on_stop=None, on_resume=None):
        if not 0 < hold_after_s < stop_after_s:
            raise ConfigError(f"need 0 < hold_after_s < stop_after_s, got {hold_after_s}, {stop_after_s}")
        self.hold_after_s, self.stop_after_s = hold_after_s, stop_after_s
        self.on_hold, self.on_stop, self.on_resume = on_hold, on_stop, on_resume
        self.state = "ok"
        self.last_beat_s = time.monotonic()
        self.events: list[tuple[float, str]] = []  # (monotonic s, state entered)

    def beat(self, now: float | None = None) -> None:
        self.last_beat_s = time.monotonic() if now is None else now
        if self.state == "hold":
            self._enter("ok", self.on_resume)

    def check(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        age = now - self.last_beat_s
        if self.state != "stop" and age > self.stop_after_s:
            if self.state == "ok":
                self._enter("hold", self.on_hold, f"no heartbeat for {age:.2f} s")
            self._enter("stop", self.on_stop, f"no heartbeat for {age:.2f} s")
        elif self.state == "ok" and age > self.hold_after_s:
            self._enter("hold", self.on_hold, f"no heartbeat for {age:.2f} s")
        return self.state

    def rearm(self) -> None:
        self.state, self.last_beat_s = "ok", time.monotonic()

    def _enter(self, state: str, fn: Callable | None, *args) -> None:
        self.state = state
        self.events.append((time.monotonic(), state))
        if fn is not None:
            fn(*args)  # the receiver's callbacks never raise (StationLinkReceiver._safely)


class StationLinkReceiver(ThreadedSource):
    """The rig host's end: an operator source fed by the signed MAVLink stream."""

    def __init__(
        self,
        key: bytes,
        host: str = "127.0.0.1",
        port: int = 14600,
        hold_after_s: float = 0.3,
        stop_after_s: float = 1.0,
        on_hold: Callable[[str], None] | None = None,
        on_stop: Callable[[str], None] | None = None,
        on_resume: Callable[[], None] | None = None,
        state: OperatorState | None = None,
    ):
        super().__init__(state)
        if len(key) != KEY_BYTES:
            raise LinkKeyError(f"the link key must be {KEY_BYTES} bytes, got {len(key)}")
        self.key, self.host, self.port = key, host, port
        self.counters = LinkCounters()
        self.watchdog = LinkWatchdog(hold_after_s, stop_after_s, self._hold, self._stop_rig, self._beats_back)
        self._on_hold, self._on_stop, self._on_resume = on_hold, on_stop, on_resume
        self._held = False  # the rig was held and has not been resumed
        self._released = False  # since the heartbeats came back, the operator released the clutch
        self._last_seq: dict[tuple[int, int], int] = {}
        self.last_sender_t_us: int | None = None  # the operator PC's clock, kept beside ours
        self.sock: socket.socket | None = None
        self.mav = None

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname() if self.sock else (self.host, self.port)

    def _open(self) -> None:
        d = dialect()
        self.mav = d.MAVLink(None, srcSystem=255, srcComponent=0)
        self.mav.signing.secret_key = self.key
        self.mav.signing.timestamp = signing_timestamp()
        self.mav.signing.allow_unsigned_callback = None
        self._error = d.MAVError
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((self.host, self.port))
        self.sock.settimeout(0.01)
        self.watchdog.rearm()

    def _close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(2048)
            except TimeoutError:
                data = None
            except OSError:
                return
            if data:
                self.handle_datagram(data, time.monotonic_ns())
            self.watchdog.check()

    def handle_datagram(self, data: bytes, t_ns: int) -> bool:
        """Check, decode and apply one datagram; return whether it was accepted."""
        problem = signature_problem(data, self.key)
        if problem is not None:
            setattr(self.counters, problem, getattr(self.counters, problem) + 1)
            return False
        try:
            msgs = self.mav.parse_buffer(data)
        except self._error as exc:
            if (
                "signature" in str(exc).lower()
            ):  # the signature is right (checked above): the timestamp is not
                self.counters.replayed += 1
            else:
                self.counters.malformed += 1
            self.mav.buf, self.mav.buf_index = bytearray(), 0
            return False
        if not msgs:
            self.counters.malformed += 1
            return False
        for msg in msgs:
            self._apply(msg, t_ns)
        return True

    def _apply(self, msg, t_ns: int) -> None:
        self.counters.accepted += 1
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        if src in self._last_seq:
            self.counters.seq_gaps += (seq - self._last_seq[src] - 1) % 256
        self._last_seq[src] = seq
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.counters.heartbeats += 1
            self.watchdog.beat()
        elif kind == "LIMA_OPERATOR_FRAME":
            self.counters.frames += 1
            self.last_sender_t_us = msg.time_usec
            pose, glove, ages = np.asarray(msg.wrist_pose), np.asarray(msg.glove), msg.age_usec
            for i, side in enumerate(SIDES):
                ok = bool(msg.flags & FLAGS[f"wrist_{side}"])
                self.state.update_wrist(
                    side, pose[7 * i : 7 * i + 7] if ok else None, ok, t_ns=t_ns - ages[i] * 1000
                )
                ok = bool(msg.flags & FLAGS[f"glove_{side}"])
                g = glove[N_GLOVE * i : N_GLOVE * (i + 1)] if ok else None
                self.state.update_glove(side, g, ok, t_ns=t_ns - ages[2 + i] * 1000)
            engaged = bool(msg.flags & FLAGS["engaged"])
            self.state.set_engaged(engaged, t_ns=t_ns)
            if self._held and self.watchdog.state == "ok":  # heartbeats are back: wait for a re-engage
                if not engaged:
                    self._released = True
                elif self._released:
                    self._resume()

    def _hold(self, reason: str) -> None:
        self.counters.holds += 1
        self._held, self._released = True, False
        if self._on_hold is not None:
            self._safely("hold", self._on_hold, f"operator link: {reason}")

    def _beats_back(self) -> None:
        """Heartbeats after a hold: the rig stays held until the operator re-engages the clutch."""
        self._released = False

    def _resume(self) -> None:
        self._held = False
        self.counters.resumes += 1
        if self._on_resume is not None:
            self._safely("resume", self._on_resume)

    def _stop_rig(self, reason: str) -> None:
        self.counters.stops += 1
        self._held = False  # a stop is latched: only rearming the rig moves it again
        if self._on_stop is not None:
            self._safely("stop", self._on_stop, f"operator link: {reason}")

    def _safely(self, what: str, fn: Callable, *args) -> None:
        """Run a watchdog callback; what it raises is counted, and a failed hold or resume escalates
        to a stop, so the receiver thread never dies of it."""
        try:
            fn(*args)
        except Exception as exc:
            self.counters.callback_errors.append(f"{what}: {type(exc).__name__}: {exc}")
            if what != "stop" and self._on_stop is not None:
                try:
                    self.counters.stops += 1
                    self._on_stop(f"operator link: {what} failed ({type(exc).__name__}: {exc})")
                except Exception as exc2:
                    self.counters.callback_errors.append(f"stop: {type(exc2).__name__}: {exc2}")


class StationLinkSender:
    """The operator PC's end: signs and sends operator frames and heartbeats to the rig host."""

    def __init__(self, key: bytes, to: tuple[str, int], system_id: int = 1, link_id: int = 0):
        if len(key) != KEY_BYTES:
            raise LinkKeyError(f"the link key must be {KEY_BYTES} bytes, got {len(key)}")
        d = dialect()
        self.to = to
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.mav = d.MAVLink(_DatagramWriter(self.sock, to), srcSystem=system_id, srcComponent=1)
        self.mav.signing.secret_key = key
        self.mav.signing.link_id = link_id
        self.mav.signing.sign_outgoing = True
        self.mav.signing.timestamp = signing_timestamp()
        self.sent = 0

    def _stamp(self) -> None:
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, signing_timestamp())

    def send_frame(self, frame: OperatorFrame, t_ns: int | None = None) -> None:
        self._stamp()
        self.mav.send(encode_frame(self.mav, frame, time.monotonic_ns() if t_ns is None else t_ns))
        self.sent += 1

    def send_heartbeat(self) -> None:
        self._stamp()
        self.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE
        self.sent += 1

    def close(self) -> None:
        self.sock.close()


class _DatagramWriter:
    """The ``file`` pymavlink writes packets to: one datagram per packet."""

    def __init__(self, sock: socket.socket, to: tuple[str, int]):
        self.sock, self.to = sock, to

    def write(self, buf: bytes) -> None:
        self.sock.sendto(bytes(buf), self.to)


def signed_timestamp_of(packet: bytes) -> int:
    """The signing timestamp carried by a signed packet (for tests and diagnostics)."""
    lo, hi = struct.unpack("<IH", packet[-12:-6])
    return lo + (hi << 32)
