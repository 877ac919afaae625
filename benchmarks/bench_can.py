"""CAN round trip on python-can's virtual bus: one MIT-mode command frame out, the simulated actuator's
reply back (MitMotorBus.command, 22 motors like a CAN hand, and 1 motor), vs the peer: a bare python-can
send/recv echo of an 8-byte frame with no protocol work.

    .venv/bin/python -m benchmarks.bench_can [--rounds 2000] [--out benchmarks/results/can.md]
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np


def _summ(t):
    t = np.asarray(t) * 1e6
    return {"n": len(t), "median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99))}


def bench_mit(n_motors, rounds):
    import can

    from robots.can_mit import MitMotor, MitMotorBus
    from robots.mit_protocol import MitRanges
    from robots.mit_sim_node import MitActuatorNode

    ch = f"bench_mit_{n_motors}"
    host, peer = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    node = MitActuatorNode(peer, {i: MitRanges() for i in range(1, n_motors + 1)}).start()
    mb = MitMotorBus(host, {f"m{i}": MitMotor(i) for i in range(1, n_motors + 1)}, reply_timeout_s=0.05)
    mb.enable()
    times = []
    for k in range(rounds):
        t0 = time.perf_counter()
        mb.positions(**{f"m{i}": 0.1 * np.sin(k * 0.01) for i in range(1, n_motors + 1)})
        times.append(time.perf_counter() - t0)
    node.stop()
    host.shutdown()
    peer.shutdown()
    return _summ(times) | {"timeouts": mb.counters.timeouts}


def bench_echo(rounds):
    import can

    host, peer = (
        can.Bus(interface="virtual", channel="bench_echo"),
        can.Bus(interface="virtual", channel="bench_echo"),
    )
    stop = threading.Event()

    def echo():
        while not stop.is_set():
            m = peer.recv(timeout=0.02)
            if m is not None:
                peer.send(can.Message(arbitration_id=0, data=m.data, is_extended_id=False))

    th = threading.Thread(target=echo, daemon=True)
    th.start()
    times = []
    msg = can.Message(arbitration_id=1, data=bytes(8), is_extended_id=False)
    for _ in range(rounds):
        t0 = time.perf_counter()
        host.send(msg)
        host.recv(timeout=0.05)
        times.append(time.perf_counter() - t0)
    stop.set()
    th.join()
    host.shutdown()
    peer.shutdown()
    return _summ(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=2000)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/can.md"))
    a = ap.parse_args()
    from workflows.machine import describe

    echo, one, hand = bench_echo(a.rounds), bench_mit(1, a.rounds), bench_mit(22, a.rounds // 4)
    res = {"machine": describe(), "bare_echo": echo, "mit_1_motor": one, "mit_22_motors": hand,
           "ratio_1_motor_median": one["median_us"] / echo["median_us"]}  # fmt: skip
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.with_suffix(".json").write_text(json.dumps(res, indent=2))
    m = res["machine"]
    lines = [
        "# CAN round trip on python-can's virtual bus", "",
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, Python {m['python']}, {m['platform']}.",
        f"Command: `.venv/bin/python -m benchmarks.bench_can --rounds {a.rounds}`. Shared machine.", "",
        "| path | rounds | median us | p99 us |", "|---|---|---|---|",
        f"| bare send/recv echo (peer) | {echo['n']} | {echo['median_us']:.0f} | {echo['p99_us']:.0f} |",
        f"| MitMotorBus, 1 motor | {one['n']} | {one['median_us']:.0f} | {one['p99_us']:.0f} |",
        f"| MitMotorBus, 22 motors | {hand['n']} | {hand['median_us']:.0f} | {hand['p99_us']:.0f} |",
        "", f"Ratio MIT 1 motor / bare echo (median): {res['ratio_1_motor_median']:.2f}x. Timeouts: "
        f"{one['timeouts']} (1 motor), {hand['timeouts']} (22 motors).", "",
        "The virtual bus is an in-process queue: these are host-side software costs (pack, send, the",
        "simulated node's reply, unpack), not wire time on a real bus.", "",
    ]  # fmt: skip
    a.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
