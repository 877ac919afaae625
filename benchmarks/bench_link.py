"""Operator-station link on loopback at 250 Hz: one-way latency (send -> accepted into the operator state),
jitter and loss, signed MAVLink 2 through StationLinkReceiver vs the peer: a plain unsigned UDP datagram
of the same payload (struct-packed floats) decoded by a bare socket reader.

    .venv/bin/python -m benchmarks.bench_link [--seconds 10] [--out benchmarks/results/link.md]
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np

RATE_HZ = 250.0


def _frame(t_ns):
    from retarget.operator_frame import OperatorFrame

    f = OperatorFrame(t_ns=t_ns)
    for s in ("left", "right"):
        f.wrist_pose[s], f.wrist_valid[s], f.wrist_t_ns[s] = (
            np.array([0.1, 0.2, 0.3, 1, 0, 0, 0.0]),
            True,
            t_ns,
        )
        f.glove[s], f.glove_valid[s], f.glove_t_ns[s] = np.linspace(0, 1, 20), True, t_ns
    return f


def _pace(n, fn):
    t0 = time.monotonic()
    for k in range(n):
        fn(k)
        time.sleep(max(0.0, t0 + (k + 1) / RATE_HZ - time.monotonic()))


def _summ(lat_ns, n_sent):
    lat = np.asarray(lat_ns) * 1e-3
    return {"sent": n_sent, "received": len(lat), "loss": 1 - len(lat) / n_sent,
            "median_us": float(np.median(lat)), "p99_us": float(np.percentile(lat, 99)),
            "jitter_us": float(np.std(lat))}  # fmt: skip


def bench_signed(n):
    from teleop.station_link import StationLinkReceiver, StationLinkSender

    key = bytes(range(32))
    lat = []
    rx = StationLinkReceiver(key, "127.0.0.1", 0, hold_after_s=5, stop_after_s=10)
    orig = rx.handle_datagram

    def timed(data, t_ns):
        ok = orig(data, t_ns)
        if ok and data[7:10] != b"\x00\x00\x00":  # LIMA_OPERATOR_FRAME (not HEARTBEAT)
            lat.append(time.monotonic_ns() - rx.last_sender_t_us * 1000)
        return ok

    rx.handle_datagram = timed
    rx.start()
    tx = StationLinkSender(key, rx.address)
    tx.send_heartbeat()
    _pace(n, lambda k: tx.send_frame(_frame(time.monotonic_ns())))
    time.sleep(0.2)
    tx.close()
    rx.stop()
    return _summ(lat, n) | {
        "rejected": rx.counters.bad_signature + rx.counters.replayed + rx.counters.unsigned
    }


def bench_plain(n):
    fmt = struct.Struct("<Q4I54fB")
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.05)
    lat, stop = [], threading.Event()

    def reader():
        while not stop.is_set():
            try:
                data = rx.recv(2048)
            except TimeoutError:
                continue
            vals = fmt.unpack(data)
            lat.append(time.monotonic_ns() - vals[0] * 1000)

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = rx.getsockname()

    def send(k):
        t = time.monotonic_ns()
        f = _frame(t)
        pose = np.concatenate([f.wrist_pose["left"], f.wrist_pose["right"]])
        glove = np.concatenate([f.glove["left"], f.glove["right"]])
        tx.sendto(fmt.pack(t // 1000, 0, 0, 0, 0, *pose, *glove, 31), addr)

    _pace(n, send)
    time.sleep(0.2)
    stop.set()
    th.join()
    return _summ(lat, n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/link.md"))
    a = ap.parse_args()
    from workflows.machine import describe

    n = int(a.seconds * RATE_HZ)
    signed, plain = bench_signed(n), bench_plain(n)
    res = {"machine": describe(), "rate_hz": RATE_HZ, "frames": n, "signed_mavlink": signed,
           "plain_udp": plain,
           "ratio_median": signed["median_us"] / plain["median_us"],
           "ratio_p99": signed["p99_us"] / plain["p99_us"]}  # fmt: skip
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.with_suffix(".json").write_text(json.dumps(res, indent=2))
    m = res["machine"]
    lines = [
        "# Operator-station link on loopback, 250 Hz", "",
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, Python {m['python']}, {m['platform']}.",
        f"Command: `.venv/bin/python -m benchmarks.bench_link --seconds {a.seconds}` ({n} frames each).",
        "One-way latency = receipt into the operator state (or the bare reader) minus the sender's stamp,",
        "same host clock. The machine was shared with other work while this ran.", "",
        "| path | median us | p99 us | jitter (std) us | loss |", "|---|---|---|---|---|",
    ]  # fmt: skip
    for name, r in (
        ("signed MAVLink 2 -> StationLinkReceiver", signed),
        ("plain unsigned UDP struct (peer)", plain),
    ):
        lines.append(
            f"| {name} | {r['median_us']:.0f} | {r['p99_us']:.0f} | {r['jitter_us']:.0f} | {r['loss']:.4f} |"
        )
    lines += [
        "",
        f"Ratio signed / plain: median {res['ratio_median']:.2f}x, p99 {res['ratio_p99']:.2f}x.",
        "",
    ]
    a.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
