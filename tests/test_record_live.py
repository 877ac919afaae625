"""``lima-teleop record --operator live`` on the simulated rig: VIVE trackers read in-process through
libsurvive's Python API (faked at ``pysurvive``: its objects carry codenames and real-looking serials),
Manus gloves over the real UDP protocol from a bridge stand-in, no link and no rig file."""

import json
import socket
import sys
import threading
import time
import types

import numpy as np
import pytest
from episode_fakes import check_inspect_and_export

from recorder.episode_file import load_episode
from robots.layout import ARM_SLICES, HAND_SLICES
from robots.rig_description import home_configuration
from teleop.manus_protocol import GlovePacket, encode
from teleop.synthetic_operator import operator_motion
from workflows import teleop_cli as cli

SERIALS = {"left": b"LHR-0DFD738C", "right": b"LHR-4A1B2C3D"}


def _fake_pysurvive(t0: float) -> types.ModuleType:
    """pysurvive's SimpleContext / SimpleObject and ``survive_simple_serial_number``: each tracker is
    updated once per poll with the synthetic operator's wrist pose at the time since ``t0``. The
    codenames are given in the order that swaps the sides, as enumeration order can."""
    mod = types.ModuleType("pysurvive")

    class SurviveSimpleObject:  # the C struct a ``SimpleObject.ptr`` points to
        def __init__(self, serial):
            self.serial = serial

    class SimpleObject:
        def __init__(self, codename, side):
            self.side, self._codename = side, codename
            self.ptr = SurviveSimpleObject(SERIALS[side])

        def Name(self):
            return self._codename

        def Pose(self):
            pose = operator_motion(self.side, time.monotonic() - t0)[0]
            return types.SimpleNamespace(Pos=list(pose[:3]), Rot=list(pose[3:])), time.monotonic()

    class SimpleContext:
        def __init__(self, argv):
            self.objects = [SimpleObject(b"T20", "right"), SimpleObject(b"T21", "left")]
            self.pending: list = []

        def Running(self):
            return True

        def NextUpdated(self):
            if not self.pending:
                self.pending = list(self.objects)
                return None
            return self.pending.pop()

    mod.SimpleContext = SimpleContext
    mod.survive_simple_serial_number = lambda ptr: ptr.serial
    return mod


def _glove_bridge(port: int, stop: threading.Event, t0: float) -> threading.Thread:
    """What the Manus bridge sends: one 100-byte datagram per hand and sample, 90 Hz."""

    def run():
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        seq = 0
        while not stop.is_set():
            for side in ("left", "right"):
                deg = operator_motion(side, time.monotonic() - t0)[1]
                packet = GlovePacket(seq, time.monotonic_ns(), side, True, np.asarray(deg, np.float32))
                sock.sendto(encode(packet), ("127.0.0.1", port))
            seq += 1
            time.sleep(1 / 90)
        sock.close()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_record_live_devices_on_the_simulated_rig(tmp_path, monkeypatch, capsys):
    t0 = time.monotonic()
    monkeypatch.setitem(sys.modules, "pysurvive", _fake_pysurvive(t0))
    port = _free_udp_port()
    stop = threading.Event()
    bridge = _glove_bridge(port, stop, t0)
    out = tmp_path / "live"
    try:
        rc = cli.main([
            "record", "--rig", "sim", "--task", "stack_cup", "--operator", "live", "--trackers", "survive",
            "--left-serial", SERIALS["left"].decode(), "--right-serial", SERIALS["right"].decode(),
            "--glove-host", "127.0.0.1", "--glove-port", str(port), "--clutch", "always",
            "--episodes", "1", "--seconds", "2", "--image-size", "64", "--auto", "--out", str(out),
        ])  # fmt: skip
    finally:
        stop.set()
        bridge.join(2)
    log = capsys.readouterr()
    assert rc == 0, log.err[-2000:]
    (path,) = sorted(out.glob("episode_*.h5"))
    ep = load_episode(path)
    n = len(ep["state"])
    assert 50 <= n <= 61 and ep["attrs"]["operator"] == "live"
    counts = json.loads(ep["attrs"]["counts"])
    assert counts["operator_samples"] > 4 * n  # four streams (two trackers, two gloves) at >= 30 Hz
    # each side followed its own tracker (matched by serial, not by the swapped codenames): the
    # synthetic motion moves both wrists, so both arms' commands leave home, and the gloves close the hands
    home = home_configuration()
    for side in ("left", "right"):
        assert np.abs(ep["action"][:, ARM_SLICES[side]] - home[ARM_SLICES[side]]).max() > 1e-3, side
        assert np.ptp(ep["action"][:, HAND_SLICES[side]], axis=0).max() > 1e-3, side
    check_inspect_and_export(out, tmp_path, capsys, "sim")


def test_live_needs_both_tracker_serials(tmp_path, capsys):
    rc = cli.main(["record", "--operator", "live", "--left-serial", "A", "--out", str(tmp_path)])
    assert rc == 2 and "--right-serial" in capsys.readouterr().err


def test_the_clutch_key_needs_a_terminal(tmp_path, capsys):
    args = ["record", "--operator", "live", "--left-serial", "A", "--right-serial", "B", "--auto"]
    rc = cli.main([*args, "--out", str(tmp_path)])
    assert rc == 2 and "--clutch always" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--left-serial", "X", "--right-serial", "X"]])
def test_one_tracker_cannot_be_both_wrists(tmp_path, capsys, argv):
    rc = cli.main(["record", "--operator", "live", *argv, "--clutch", "always", "--out", str(tmp_path)])
    assert rc == 2 and "same tracker" in capsys.readouterr().err
