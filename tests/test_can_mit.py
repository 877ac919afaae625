"""CAN over python-can's real ``virtual`` interface, with a simulated MIT-mode actuator node on the bus."""

import itertools
import time

import can
import pytest

from robots.can_mit import CAN_ERR_BUSOFF, MitMotor, MitMotorBus
from robots.errors import DeviceTimeoutError, SafetyStopError
from robots.mit_protocol import MitRanges
from robots.mit_sim_node import MitActuatorNode

_channels = itertools.count()


@pytest.fixture
def bus_pair():
    ch = f"test_can_mit_{next(_channels)}"
    host, peer = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    node = MitActuatorNode(peer, {1: MitRanges(), 2: MitRanges()}).start()
    yield host, node
    node.stop()
    host.shutdown()
    peer.shutdown()


def test_round_trip_tracks_position(bus_pair):
    host, node = bus_pair
    mb = MitMotorBus(host, {"a": MitMotor(1), "b": MitMotor(2)}, reply_timeout_s=0.05)
    enabled = mb.enable()
    assert set(enabled) == {"a", "b"} and node.motors[1].enabled
    deadline = time.monotonic() + 5.0  # simulated time is wall time; the PD settles in about 0.3 s
    while time.monotonic() < deadline:
        out = mb.positions(a=0.5, b=-0.3)
        if abs(out["a"].p - 0.5) < 0.01 and abs(out["b"].p + 0.3) < 0.01:
            break
        time.sleep(0.002)
    assert out["a"].p == pytest.approx(0.5, abs=0.02) and out["b"].p == pytest.approx(-0.3, abs=0.02)
    assert mb.counters.timeouts == 0 and mb.counters.replies == mb.counters.sent


def test_silent_motor_times_out_then_faults(bus_pair):
    host, node = bus_pair
    mb = MitMotorBus(host, {"a": MitMotor(1), "b": MitMotor(2)}, reply_timeout_s=0.02, max_missed=3)
    mb.enable()
    node.drop_replies.add(2)
    out = mb.positions(a=0.1, b=0.1)
    assert out["b"] is None and out["a"] is not None and mb.counters.timeouts == 1
    mb.positions(a=0.1, b=0.1)
    with pytest.raises(DeviceTimeoutError, match=r"\['b'\] missed 3"):
        mb.positions(a=0.1, b=0.1)


def test_enable_names_missing_motor(bus_pair):
    host, _ = bus_pair
    mb = MitMotorBus(host, {"a": MitMotor(1), "ghost": MitMotor(9)}, reply_timeout_s=0.02)
    with pytest.raises(DeviceTimeoutError, match="ghost"):
        mb.enable()


def test_error_frames_counted_and_bus_off_latches(bus_pair):
    host, node = bus_pair
    mb = MitMotorBus(host, {"a": MitMotor(1)}, reply_timeout_s=0.02)
    mb.enable()
    node.send_error_frame(0x004 | 0x008)  # controller + protocol error
    mb.positions(a=0.0)
    assert mb.counters.error_frames == {"controller": 1, "protocol": 1} and mb.stopped_reason is None
    node.send_error_frame(CAN_ERR_BUSOFF)
    mb.positions(a=0.0)  # the error frame arrives while collecting this reply
    assert mb.counters.bus_off == 1
    with pytest.raises(SafetyStopError, match="bus-off"):
        mb.positions(a=0.0)
    mb.recover()
    assert mb.positions(a=0.0)["a"] is not None


def test_driver_error_code_surfaced(bus_pair):
    host, node = bus_pair
    mb = MitMotorBus(host, {"a": MitMotor(1)}, reply_timeout_s=0.05)
    mb.enable()
    node.motors[1].error_code = 5
    mb.positions(a=0.0)
    assert mb.fault_codes == {"a": 5}


def test_config_errors():
    with pytest.raises(ValueError, match="can_id"):
        MitMotor(0)
    with pytest.raises(ValueError, match="unique"):
        MitMotorBus(object(), {"a": MitMotor(1), "b": MitMotor(1)})


def test_a_full_transmit_queue_is_waited_out_not_fatal():
    """22 set points back to back overflow SocketCAN's default queue of 10 (ENOBUFS)."""
    from hardware_fakes import BoundedTxBus

    ch = f"test_can_mit_{next(_channels)}"
    host, peer = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    node = MitActuatorNode(peer, {i: MitRanges() for i in range(1, 23)}).start()
    try:
        # the queue drains at 10 kbit/s (13 ms a frame), not 1 Mbit/s: at 130 us a frame a host slower
        # than one send per 130 us never fills it (a full suite here once sent 44 with tx_full 0)
        tx = BoundedTxBus(host, txqueuelen=10, bitrate=10_000)
        with pytest.raises(can.CanOperationError, match="No buffer space"):  # the fake refuses as the kernel
            for i in range(1, 23):
                tx.send(can.Message(arbitration_id=i, data=b"\xff" * 8, is_extended_id=False))
        time.sleep(0.01)
        while host.recv(timeout=0.01) is not None:  # the replies to those frames
            pass
        # a send waits out a full queue until the reply timeout: long enough for frames 13 ms apart
        mb = MitMotorBus(tx, {f"m{i}": MitMotor(i) for i in range(1, 23)}, reply_timeout_s=1.0)
        mb.enable()
        out = mb.positions(**{f"m{i}": 0.1 for i in range(1, 23)})
        assert all(s is not None for s in out.values()) and mb.counters.send_errors == 0
        assert mb.counters.tx_full > 0 and tx.refused > 1  # the queue filled, and the sends waited
    finally:
        node.stop()
        host.shutdown()
        peer.shutdown()


def test_replies_are_matched_by_arbitration_id_as_well(bus_pair):
    host, node = bus_pair
    mb = MitMotorBus(host, {"a": MitMotor(1), "b": MitMotor(2)}, reply_timeout_s=0.05)
    mb.enable()
    p_before = mb.state["a"].p
    # another node on the bus whose frames happen to start with our motor's id
    node.bus.send(
        can.Message(arbitration_id=0x123, data=bytes([1, 0xFF, 0xFF, 0x80, 0x08, 0x00]), is_extended_id=False)
    )
    mb.positions(a=p_before, b=0.0)
    assert mb.counters.foreign >= 1 and mb.state["a"].p == pytest.approx(p_before, abs=0.05)


def test_motor_ids_must_fit_the_reply_byte(tmp_path):
    with pytest.raises(ValueError, match=r"1\.\.255"):
        MitMotor(300)
    from robots.rig_file import load_rig_file

    ids = ", ".join(str(i) for i in range(250, 272))
    p = tmp_path / "rig.yaml"
    p.write_text(f"hands:\n  left: {{driver: can, channel: can0, motor_ids: [{ids}]}}\n")
    with pytest.raises(ValueError, match=r"outside 1\.\.255"):
        load_rig_file(p)
