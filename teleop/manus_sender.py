"""Reference sender of the glove stream: plays a recorded operator stream's glove samples to UDP at
their native timing, exactly as the Manus bridge would send live data.

    python -m teleop.manus_sender RECORDING.jsonl [--host 127.0.0.1] [--port 9760] [--speed 1] [--loop]
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

from robots.errors import ConfigError
from teleop.manus_protocol import DEFAULT_PORT, GlovePacket, encode
from teleop.operator_stream import StreamFormatError, iter_kind, read_stream


def send_recording(
    path: str | Path, host: str = "127.0.0.1", port: int = DEFAULT_PORT, speed: float = 1.0, loops: int = 1
) -> int:
    """Send every glove sample of ``path``; returns how many datagrams were sent."""
    if speed <= 0:
        raise ConfigError(f"speed must be > 0, got {speed}")
    _, samples = read_stream(path)
    gloves = list(iter_kind(samples, "glove"))
    if not gloves:
        raise StreamFormatError(f"{path}: no glove samples to send")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    seq = {"left": 0, "right": 0}
    sent = 0
    try:
        for _ in range(loops):
            t0 = time.monotonic_ns()
            first = gloves[0].t_ns
            for s in gloves:
                due = t0 + (s.t_ns - first) / speed
                while (wait := due - time.monotonic_ns()) > 0:
                    time.sleep(min(wait * 1e-9, 0.002))
                pkt = GlovePacket(seq[s.side], time.monotonic_ns(), s.side, s.valid, s.angles_deg)  # type: ignore[index,arg-type]
                sock.sendto(encode(pkt), (host, port))
                seq[s.side] += 1  # type: ignore[index]
                sent += 1
    finally:
        sock.close()
    return sent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teleop.manus_sender", description=__doc__)
    ap.add_argument("recording", type=Path)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT)
    ap.add_argument("--speed", type=float, default=1.0, help="playback speed factor")
    ap.add_argument("--loop", type=int, default=1, help="times to play the recording")
    a = ap.parse_args(argv)
    try:
        n = send_recording(a.recording, a.host, a.port, a.speed, a.loop)
    except (StreamFormatError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"sent {n} glove samples to {a.host}:{a.port}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
