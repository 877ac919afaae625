"""The MIT-mode motor protocol (the mini-cheetah actuator firmware, adopted by many CAN actuators).

A command is one 8-byte frame to the motor's CAN id: position (16 bit), velocity (12), kp (12), kd (12)
and feed-forward torque (12), each a linear map of ``[min, max]`` onto the unsigned range. The motor
answers with its state: motor id (8 bit), position (16), velocity (12), torque (12), and on drivers with
the 8-byte variant, temperature (byte 6, degrees C + 40) and an error code (byte 7). Three special
frames switch the driver: enter motor mode (FF..FC), exit (FF..FD) and set zero (FF..FE).

The ranges are firmware settings, not protocol constants: they must match the driver (the rig file
sets them per motor model), or every value is scaled wrongly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robots.errors import ConfigError, MitFrameError

ENTER_MOTOR_MODE = bytes([0xFF] * 7 + [0xFC])
EXIT_MOTOR_MODE = bytes([0xFF] * 7 + [0xFD])
SET_ZERO = bytes([0xFF] * 7 + [0xFE])
SPECIAL_FRAMES = {ENTER_MOTOR_MODE: "enter", EXIT_MOTOR_MODE: "exit", SET_ZERO: "zero"}


@dataclass(frozen=True)
class MitRanges:
    """Value ranges the driver firmware maps onto its integer fields (defaults: mini-cheetah firmware)."""

    p_max: float = 12.5  # position range is [-p_max, p_max], rad
    v_max: float = 65.0  # velocity range is [-v_max, v_max], rad/s
    kp_max: float = 500.0  # kp range is [0, kp_max], N m/rad
    kd_max: float = 5.0  # kd range is [0, kd_max], N m s/rad
    t_max: float = 18.0  # torque range is [-t_max, t_max], N m

    def __post_init__(self) -> None:
        for name in ("p_max", "v_max", "kp_max", "kd_max", "t_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"MitRanges.{name} must be a positive number, got {value}")


@dataclass(frozen=True)
class MitCommand:
    """One MIT-mode set point: the driver applies t = kp (p - p_actual) + kd (v - v_actual) + t_ff."""

    p: float  # desired position, rad
    v: float = 0.0  # desired velocity, rad/s
    kp: float = 0.0  # position gain, N m/rad
    kd: float = 0.0  # velocity gain, N m s/rad
    t_ff: float = 0.0  # feed-forward torque, N m


@dataclass(frozen=True)
class MitState:
    """A motor's reply."""

    motor_id: int  # the id in byte 0
    p: float  # position, rad
    v: float  # velocity, rad/s
    t: float  # torque (from the phase current), N m
    temperature_c: float | None = None  # 8-byte replies only
    error_code: int | None = None  # 8-byte replies only; 0 = no fault


def _to_uint(x: float, lo: float, hi: float, bits: int) -> int:
    x = min(max(x, lo), hi)
    return round((x - lo) * ((1 << bits) - 1) / (hi - lo))


def _to_float(u: int, lo: float, hi: float, bits: int) -> float:
    return u * (hi - lo) / ((1 << bits) - 1) + lo


def in_range(cmd: MitCommand, r: MitRanges) -> bool:
    """Whether every field fits the ranges (fields outside are saturated by :func:`pack_command`)."""
    return (
        abs(cmd.p) <= r.p_max
        and abs(cmd.v) <= r.v_max
        and 0 <= cmd.kp <= r.kp_max
        and 0 <= cmd.kd <= r.kd_max
        and abs(cmd.t_ff) <= r.t_max
    )


def pack_command(cmd: MitCommand, r: MitRanges) -> bytes:
    """The 8-byte command frame. Values outside the ranges saturate; non-finite values raise."""
    fields = (cmd.p, cmd.v, cmd.kp, cmd.kd, cmd.t_ff)
    if not all(math.isfinite(f) for f in fields):
        raise MitFrameError(f"MIT command has non-finite fields: {cmd}")
    p = _to_uint(cmd.p, -r.p_max, r.p_max, 16)
    v = _to_uint(cmd.v, -r.v_max, r.v_max, 12)
    kp = _to_uint(cmd.kp, 0.0, r.kp_max, 12)
    kd = _to_uint(cmd.kd, 0.0, r.kd_max, 12)
    t = _to_uint(cmd.t_ff, -r.t_max, r.t_max, 12)
    return bytes([
        p >> 8, p & 0xFF,
        v >> 4, ((v & 0xF) << 4) | (kp >> 8), kp & 0xFF,
        kd >> 4, ((kd & 0xF) << 4) | (t >> 8), t & 0xFF,
    ])  # fmt: skip


def unpack_command(data: bytes, r: MitRanges) -> MitCommand:
    """Decode a command frame (what a motor does with it; the simulated node uses this)."""
    if len(data) != 8:
        raise MitFrameError(f"MIT command frame must have 8 bytes, got {len(data)}")
    if bytes(data) in SPECIAL_FRAMES:
        raise MitFrameError(f"frame {bytes(data).hex()} is the special frame {SPECIAL_FRAMES[bytes(data)]!r}")
    p = (data[0] << 8) | data[1]
    v = (data[2] << 4) | (data[3] >> 4)
    kp = ((data[3] & 0xF) << 8) | data[4]
    kd = (data[5] << 4) | (data[6] >> 4)
    t = ((data[6] & 0xF) << 8) | data[7]
    return MitCommand(
        _to_float(p, -r.p_max, r.p_max, 16), _to_float(v, -r.v_max, r.v_max, 12),
        _to_float(kp, 0.0, r.kp_max, 12), _to_float(kd, 0.0, r.kd_max, 12),
        _to_float(t, -r.t_max, r.t_max, 12),
    )  # fmt: skip


def pack_state(s: MitState, r: MitRanges) -> bytes:
    """A reply frame: 6 bytes, or 8 when temperature and error code are given."""
    p = _to_uint(s.p, -r.p_max, r.p_max, 16)
    v = _to_uint(s.v, -r.v_max, r.v_max, 12)
    t = _to_uint(s.t, -r.t_max, r.t_max, 12)
    out = [s.motor_id & 0xFF, p >> 8, p & 0xFF, v >> 4, ((v & 0xF) << 4) | (t >> 8), t & 0xFF]
    if s.temperature_c is not None or s.error_code is not None:
        temp = round((s.temperature_c if s.temperature_c is not None else 0.0) + 40)
        out += [min(max(temp, 0), 255), (s.error_code or 0) & 0xFF]
    return bytes(out)


def unpack_state(data: bytes, r: MitRanges) -> MitState:
    """Decode a reply frame (6 or 8 bytes)."""
    if len(data) not in (6, 8):
        raise MitFrameError(f"MIT reply frame must have 6 or 8 bytes, got {len(data)}: {bytes(data).hex()}")
    p = (data[1] << 8) | data[2]
    v = (data[3] << 4) | (data[4] >> 4)
    t = ((data[4] & 0xF) << 8) | data[5]
    temp = float(data[6]) - 40 if len(data) == 8 else None
    err = int(data[7]) if len(data) == 8 else None
    return MitState(
        int(data[0]), _to_float(p, -r.p_max, r.p_max, 16), _to_float(v, -r.v_max, r.v_max, 12),
        _to_float(t, -r.t_max, r.t_max, 12), temp, err,
    )  # fmt: skip


def resolution(r: MitRanges) -> MitCommand:
    """One integer step of each field: the best the protocol can resolve."""
    return MitCommand(
        2 * r.p_max / 65535, 2 * r.v_max / 4095, r.kp_max / 4095, r.kd_max / 4095, 2 * r.t_max / 4095
    )
