"""Operator streams on disk, the Manus glove datagram, and the glove stream over a real UDP socket."""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest

from retarget.operator_frame import OperatorFrame, OperatorFrameError
from teleop.manus_protocol import PACKET_SIZE, GlovePacket, GloveProtocolError, decode, encode
from teleop.manus_receiver import ManusGloveReceiver
from teleop.manus_sender import main as sender_main
from teleop.manus_sender import send_recording
from teleop.operator_state import OperatorState
from teleop.operator_stream import StreamFormatError, StreamSample, StreamWriter, read_stream


def _glove_recording(path, n=120, hz=90.0, seed=0):
    rng = np.random.default_rng(seed)
    truth = []
    with StreamWriter(path, operator="t") as w:
        for i in range(n):
            for side in ("left", "right"):
                a = rng.uniform(-20, 90, 20)
                truth.append((side, a))
                w.write(StreamSample(int(i * 1e9 / hz), "glove", side, angles_deg=a, valid=True))
    return truth


def test_stream_round_trip_and_errors(tmp_path):
    path = tmp_path / "s.jsonl"
    with StreamWriter(path, operator="ann") as w:
        w.write(StreamSample(5, "wrist", "left", pose=np.array([1, 2, 3, 1, 0, 0, 0.0])))
        w.write(StreamSample(1, "clutch", engaged=False))
        w.write(StreamSample(9, "marker", label="pose:fist"))
    header, samples = read_stream(path)
    assert header["operator"] == "ann"
    assert [s.kind for s in samples] == ["clutch", "wrist", "marker"]  # sorted by time
    np.testing.assert_array_equal(samples[1].pose, [1, 2, 3, 1, 0, 0, 0])
    lines = path.read_text().splitlines()
    bad = tmp_path / "bad.jsonl"
    bad.write_text(
        lines[0] + "\n" + json.dumps({"t_ns": 3, "kind": "glove", "side": "left", "angles_deg": [1, 2]})
    )
    with pytest.raises(StreamFormatError, match=r"bad\.jsonl:2: field 'angles_deg' must have 20"):
        read_stream(bad)
    bad.write_text('{"format": "something-else"}\n')
    with pytest.raises(StreamFormatError, match="not a lima-operator-stream"):
        read_stream(bad)
    with pytest.raises(StreamFormatError, match="does not exist"):
        read_stream(tmp_path / "missing.jsonl")


def test_glove_datagram_round_trip_and_rejects():
    p = GlovePacket(7, 123456789, "right", True, np.linspace(-10, 80, 20))
    data = encode(p)
    assert len(data) == PACKET_SIZE
    q = decode(data)
    assert (q.seq, q.device_t_ns, q.side, q.valid) == (7, 123456789, "right", True)
    np.testing.assert_allclose(q.angles_deg, p.angles_deg, atol=1e-4)
    with pytest.raises(GloveProtocolError, match="bytes"):
        decode(data[:-1])
    with pytest.raises(GloveProtocolError, match="magic"):
        decode(b"XXXX" + data[4:])
    nan = bytearray(data)
    nan[20:24] = np.float32(np.nan).tobytes()
    with pytest.raises(GloveProtocolError, match="non-finite"):
        decode(bytes(nan))
    with pytest.raises(GloveProtocolError, match="shape"):
        encode(GlovePacket(0, 0, "left", True, np.zeros(3)))


def test_reference_sender_to_receiver_over_udp(tmp_path):
    path = tmp_path / "gloves.jsonl"
    truth = _glove_recording(path, n=90)
    state = OperatorState()
    seen: list[tuple[str, np.ndarray]] = []
    orig = state.update_glove

    def spy(side, angles, valid, t_ns=None, device_t_ns=None):
        seen.append((side, np.rad2deg(angles)))
        orig(side, angles, valid, t_ns, device_t_ns)

    state.update_glove = spy  # type: ignore[method-assign]
    with ManusGloveReceiver(state, port=0) as rx:
        sent = send_recording(path, port=rx.port, speed=4.0)
        deadline = time.monotonic() + 2.0
        while rx.counts["received"] < sent and time.monotonic() < deadline:
            time.sleep(0.01)
        counts = dict(rx.counts)
    assert sent == len(truth) == 180
    assert counts["received"] == sent and counts["dropped"] == 0 and counts["malformed"] == 0
    for (side_t, a_t), (side_r, a_r) in zip(truth, seen, strict=True):
        assert side_t == side_r
        np.testing.assert_allclose(a_r, a_t, atol=1e-3)  # float32 on the wire
    frame = state.snapshot()
    assert frame.glove_valid["left"] and frame.glove_t_ns["right"] > 0


def test_receiver_counts_malformed_gaps_and_reordering():
    state = OperatorState()
    with ManusGloveReceiver(state, port=0) as rx:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

        def send(seq):
            tx.sendto(encode(GlovePacket(seq, 0, "left", True, np.zeros(20))), ("127.0.0.1", rx.port))

        send(0)
        send(1)
        send(4)  # 2 and 3 lost
        send(3)  # late: discarded
        tx.sendto(b"garbage", ("127.0.0.1", rx.port))
        expected = {"received": 3, "malformed": 1, "dropped": 2, "out_of_order": 1}
        deadline = time.monotonic() + 5.0
        # wait for every datagram: the counts reach 5 (3 received + 2 dropped) before the last two arrive
        while sum(rx.counts.values()) < sum(expected.values()) and time.monotonic() < deadline:
            time.sleep(0.01)
        tx.close()
        assert rx.counts == expected


def test_sender_cli_reports_bad_files(tmp_path, capsys):
    bad = tmp_path / "x.jsonl"
    bad.write_text("not json\n")
    assert sender_main([str(bad)]) == 2
    assert "header is not JSON" in capsys.readouterr().err


def test_operator_state_is_safe_across_threads():
    state = OperatorState()
    stop = threading.Event()

    def writer():
        i = 0
        while not stop.is_set():
            state.update_wrist("left", np.array([i, 0, 0, 1, 0, 0, 0.0]), True)
            i += 1

    th = threading.Thread(target=writer)
    th.start()
    try:
        for _ in range(2000):
            f = state.snapshot()
            if f.wrist_pose["left"] is not None:
                assert f.wrist_pose["left"].shape == (7,)
    finally:
        stop.set()
        th.join()


def test_operator_frame_validation_names_the_part():
    f = OperatorFrame(t_ns=0)
    f.glove["left"] = np.zeros(19)
    with pytest.raises(OperatorFrameError, match=r"glove\['left'\] must have shape \(20,\)"):
        f.validate()
    f = OperatorFrame(t_ns=0)
    f.wrist_pose["middle"] = np.zeros(7)
    with pytest.raises(OperatorFrameError, match="unknown sides"):
        f.validate()
