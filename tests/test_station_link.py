"""The operator-station link over real UDP sockets on 127.0.0.1: signing, rejection, gaps, watchdog."""

import socket
import time

import numpy as np
import pytest

from retarget.operator_frame import OperatorFrame
from teleop.station_link import (
    KEY_BYTES,
    LinkKeyError,
    LinkWatchdog,
    StationLinkReceiver,
    StationLinkSender,
    generate_key,
    load_key,
    signed_timestamp_of,
)

KEY = bytes(range(KEY_BYTES))


def _frame(t_ns):
    f = OperatorFrame(t_ns=t_ns)
    f.wrist_pose["left"] = np.array([0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0])
    f.wrist_valid["left"], f.wrist_t_ns["left"] = True, t_ns - 2_000_000
    f.glove["right"] = np.linspace(0, 1, 20)
    f.glove_valid["right"], f.glove_t_ns["right"] = True, t_ns
    return f


def _wait(pred, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


@pytest.fixture
def link():
    rx = StationLinkReceiver(KEY, "127.0.0.1", 0, hold_after_s=0.2, stop_after_s=0.6).start()
    tx = StationLinkSender(KEY, rx.address)
    yield rx, tx
    tx.close()
    rx.stop()


class _Tap:
    """Captures the sender's datagrams on their way (a man in the middle), then forwards or alters them."""

    def __init__(self, tx: StationLinkSender):
        self.packets: list[bytes] = []
        writer = tx.mav.file
        orig = writer.write

        def write(buf):
            self.packets.append(bytes(buf))
            orig(buf)

        writer.write = write


def test_signed_frames_arrive_in_the_operator_state(link):
    rx, tx = link
    tx.send_heartbeat()
    tx.send_frame(_frame(time.monotonic_ns()))
    assert _wait(lambda: rx.counters.frames == 1)
    snap = rx.latest()
    assert snap.wrist_valid["left"] and not snap.wrist_valid["right"]
    np.testing.assert_allclose(snap.wrist_pose["left"], [0.1, 0.2, 0.3, 1, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(snap.glove["right"], np.linspace(0, 1, 20), atol=1e-6)
    assert rx.counters.heartbeats == 1 and rx.counters.seq_gaps == 0
    assert rx.counters.unsigned == rx.counters.bad_signature == rx.counters.replayed == 0


def test_unsigned_forged_and_replayed_packets_rejected(link):
    rx, tx = link
    tap = _Tap(tx)
    tx.send_frame(_frame(time.monotonic_ns()))
    assert _wait(lambda: rx.counters.frames == 1)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    genuine = tap.packets[-1]
    raw.sendto(genuine, rx.address)  # replay of a captured packet
    other = StationLinkSender(bytes(KEY_BYTES), rx.address)  # wrong key
    other.send_frame(_frame(time.monotonic_ns()))
    unsigned = StationLinkSender(KEY, rx.address)
    unsigned.mav.signing.sign_outgoing = False
    unsigned.send_frame(_frame(time.monotonic_ns()))
    tampered = bytearray(genuine)
    tampered[20] ^= 0xFF  # a payload byte
    raw.sendto(bytes(tampered), rx.address)
    assert _wait(
        lambda: rx.counters.replayed == 1 and rx.counters.bad_signature == 2 and rx.counters.unsigned == 1
    )
    assert rx.counters.frames == 1
    for s in (raw, other, unsigned):
        s.close()


def test_forged_future_timestamp_cannot_lock_out_the_sender(link):
    """pymavlink alone records a stream's timestamp before checking the signature; the link checks first."""
    rx, tx = link
    tap = _Tap(tx)
    tx.send_frame(_frame(time.monotonic_ns()))
    assert _wait(lambda: rx.counters.frames == 1)
    forged = bytearray(tap.packets[-1])
    future = signed_timestamp_of(bytes(forged)) + 10**9
    forged[-12:-6] = future.to_bytes(6, "little")  # same stream, far-future time, stale signature
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.sendto(bytes(forged), rx.address)
    assert _wait(lambda: rx.counters.bad_signature == 1)
    tx.send_frame(_frame(time.monotonic_ns()))
    assert _wait(lambda: rx.counters.frames == 2)
    raw.close()


def test_sequence_gaps_counted(link):
    rx, tx = link
    tx.send_heartbeat()
    tx.mav.seq = (tx.mav.seq + 3) % 256  # three packets "lost" on the way
    tx.send_heartbeat()
    assert _wait(lambda: rx.counters.heartbeats == 2)
    assert rx.counters.seq_gaps == 3


def _clutch(tx, engaged):
    f = _frame(time.monotonic_ns())
    f.engaged = engaged
    tx.send_heartbeat()
    tx.send_frame(f)


def test_watchdog_holds_then_stops_and_resumes_only_on_a_re_engaged_clutch():
    calls = []
    rx = StationLinkReceiver(
        KEY, "127.0.0.1", 0, hold_after_s=0.15, stop_after_s=0.5,
        on_hold=lambda r: calls.append(("hold", time.monotonic())),
        on_stop=lambda r: calls.append(("stop", time.monotonic())),
        on_resume=lambda: calls.append(("resume", time.monotonic())),
    ).start()  # fmt: skip
    tx = StationLinkSender(KEY, rx.address)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.4:  # heartbeats at 10 Hz: no hold
            tx.send_heartbeat()
            time.sleep(0.1)
        assert calls == []
        assert _wait(lambda: [c[0] for c in calls] == ["hold"], 2.0)
        _clutch(tx, True)  # heartbeats and an engaged clutch are back: still held
        time.sleep(0.05)
        assert [c[0] for c in calls] == ["hold"] and rx.watchdog.state == "ok"
        _clutch(tx, False)  # the operator releases the pedal ...
        time.sleep(0.02)
        assert [c[0] for c in calls] == ["hold"]
        _clutch(tx, True)  # ... and engages it again: now the rig moves
        assert _wait(lambda: [c[0] for c in calls] == ["hold", "resume"], 2.0)
        assert rx.counters.resumes == 1
        t_silent = time.monotonic()
        assert _wait(lambda: [c[0] for c in calls][-1] == "stop", 3.0)
        names = [c[0] for c in calls]
        assert names == ["hold", "resume", "hold", "stop"]
        assert calls[-1][1] - t_silent > 0.5 * 0.9
        tx.send_heartbeat()  # a stop is latched: heartbeats alone do not resume
        time.sleep(0.1)
        assert rx.watchdog.state == "stop" and [c[0] for c in calls][-1] == "stop"
    finally:
        tx.close()
        rx.stop()


def test_watchdog_on_a_virtual_clock():
    events = []
    wd = LinkWatchdog(0.3, 1.0, lambda r: events.append("hold"), lambda r: events.append("stop"))
    wd.beat(now=10.0)
    assert wd.check(now=10.2) == "ok"
    assert wd.check(now=10.31) == "hold"
    assert wd.check(now=11.5) == "stop" and events == ["hold", "stop"]
    with pytest.raises(ValueError, match="hold_after_s"):
        LinkWatchdog(1.0, 0.5)


def test_key_files(tmp_path):
    key = generate_key(tmp_path / "k")
    assert load_key(tmp_path / "k") == key and (tmp_path / "k").stat().st_mode & 0o077 == 0
    (tmp_path / "short").write_text("abcd")
    with pytest.raises(LinkKeyError, match="32 bytes"):
        load_key(tmp_path / "short")
    with pytest.raises(LinkKeyError, match="cannot read"):
        load_key(tmp_path / "missing")


def test_a_hold_callback_that_raises_escalates_to_a_stop_and_the_receiver_lives():
    stops = []

    def bad_hold(reason):
        raise TimeoutError("CAN motors missed 3 replies")

    rx = StationLinkReceiver(
        KEY, "127.0.0.1", 0, hold_after_s=0.1, stop_after_s=0.4, on_hold=bad_hold, on_stop=stops.append
    ).start()
    tx = StationLinkSender(KEY, rx.address)
    try:
        tx.send_heartbeat()
        assert _wait(lambda: stops, 2.0)
        assert "hold failed (TimeoutError" in stops[0]
        assert rx.counters.callback_errors == ["hold: TimeoutError: CAN motors missed 3 replies"]
        n = rx.counters.heartbeats
        tx.send_heartbeat()  # the receiver thread still reads
        assert _wait(lambda: rx.counters.heartbeats == n + 1, 2.0) and rx._thread.is_alive()
    finally:
        tx.close()
        rx.stop()
