"""The glove stream from the Manus bridge to Python: one UDP datagram per glove sample.

The Manus SDK is C++ only, so a small bridge next to Manus Core sends each hand's ergonomics data as
it arrives. Datagram layout (little-endian, 100 bytes):

| offset | type      | field                                                            |
|--------|-----------|------------------------------------------------------------------|
| 0      | 4 bytes   | magic ``b"LMG1"``                                                |
| 4      | uint32    | sequence number, per side, +1 per sample (gaps = drops)          |
| 8      | uint64    | device time stamp, ns (the bridge's clock)                       |
| 16     | uint8     | side: 0 left, 1 right                                            |
| 17     | uint8     | flags: bit 0 = glove connected and data valid                    |
| 18     | uint16    | reserved, 0                                                      |
| 20     | 20 x f32  | ergonomics angles in degrees, Manus order (``GLOVE_ANGLE_NAMES``) |

UDP on 127.0.0.1 by default: a lost datagram only costs one sample, and the receiver never blocks
the bridge. ``teleop.manus_sender`` is the reference sender (it streams a recorded file).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from retarget.operator_frame import N_GLOVE, SIDES
from teleop.errors import GloveProtocolError

MAGIC = b"LMG1"
_HEADER = struct.Struct("<4sIQBBH")
_ANGLES = struct.Struct(f"<{N_GLOVE}f")
PACKET_SIZE = _HEADER.size + _ANGLES.size
DEFAULT_PORT = 9760


@dataclass(frozen=True)
class GlovePacket:
    seq: int
    device_t_ns: int
    side: str
    valid: bool
    angles_deg: np.ndarray  # (20,)


def encode(p: GlovePacket) -> bytes:
    if p.side not in SIDES:
        raise GloveProtocolError(f"side must be 'left' or 'right', got {p.side!r}")
    ang = np.asarray(p.angles_deg, dtype=np.float32)
    if ang.shape != (N_GLOVE,):
        raise GloveProtocolError(f"angles must have shape ({N_GLOVE},), got {ang.shape}")
    head = _HEADER.pack(MAGIC, p.seq & 0xFFFFFFFF, p.device_t_ns, SIDES.index(p.side), int(p.valid), 0)
    return head + _ANGLES.pack(*ang)


def decode(data: bytes) -> GlovePacket:
    if len(data) != PACKET_SIZE:
        raise GloveProtocolError(f"glove datagram must be {PACKET_SIZE} bytes, got {len(data)}")
    magic, seq, t, side, flags, _ = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise GloveProtocolError(f"bad magic {magic!r} (expected {MAGIC!r})")
    if side > 1:
        raise GloveProtocolError(f"bad side byte {side}")
    ang = np.array(_ANGLES.unpack_from(data, _HEADER.size), dtype=float)
    if not np.all(np.isfinite(ang)):
        raise GloveProtocolError("non-finite glove angles")
    return GlovePacket(seq, t, SIDES[side], bool(flags & 1), ang)
