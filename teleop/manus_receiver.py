"""Receives the Manus glove stream (see :mod:`teleop.manus_protocol`) on its own thread."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np

from teleop.manus_protocol import DEFAULT_PORT, PACKET_SIZE, GloveProtocolError, decode
from teleop.operator_state import OperatorState


class ManusGloveReceiver:
    """Binds a UDP socket (127.0.0.1 by default) and writes each valid sample into an OperatorState.

    Counted, never raised: malformed datagrams, sequence gaps (dropped samples) and samples that arrive
    out of order (discarded).
    """

    def __init__(self, state: OperatorState, host: str = "127.0.0.1", port: int = DEFAULT_PORT):
        self.state, self.host = state, host
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.counts = {"received": 0, "malformed": 0, "dropped": 0, "out_of_order": 0}
        self._last_seq: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="manus-receiver", daemon=True)

    def start(self) -> ManusGloveReceiver:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self.sock.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(PACKET_SIZE + 1)
            except TimeoutError:
                continue
            except OSError:
                return
            t = time.monotonic_ns()
            try:
                p = decode(data)
            except GloveProtocolError:
                self.counts["malformed"] += 1
                continue
            last = self._last_seq.get(p.side)
            if last is not None:
                gap = (p.seq - last) & 0xFFFFFFFF
                if gap == 0 or gap > 0x7FFFFFFF:
                    self.counts["out_of_order"] += 1
                    continue
                self.counts["dropped"] += gap - 1
            self._last_seq[p.side] = p.seq
            self.counts["received"] += 1
            self.state.update_glove(
                p.side, np.deg2rad(p.angles_deg), p.valid, t_ns=t, device_t_ns=p.device_t_ns
            )

    def __enter__(self) -> ManusGloveReceiver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
