"""``lima-teleop record --rig real`` end to end: faked UR controllers, a CAN hand on python-can's virtual
bus, a faked Sharpa SDK hand, cameras through librealsense's software device, and operator frames over
the signed link on 127.0.0.1; the episode is then inspected and exported to LeRobot."""

import json
import socket
import textwrap
import threading
import time

import can
import numpy as np
import pytest
from episode_fakes import check_inspect_and_export
from hardware_fakes import FakeSharpaSdk, FakeUrController, rtde_factory
from test_real_rig import _push, _software_camera

from recorder.episode_file import load_episode
from robots.layout import ARM_SLICES
from robots.mit_protocol import MitRanges
from robots.mit_sim_node import MitActuatorNode
from robots.real_rig import RealRig
from robots.rig_description import home_configuration
from teleop.link_sender import stream
from teleop.sources import ScriptedOperator
from teleop.station_link import StationLinkSender, generate_key, load_key
from teleop.synthetic_operator import operator_motion
from workflows import teleop_cli as cli

HOME = home_configuration()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


RIG = """
fps: 30
arms:
  left: {{ip: 10.0.0.1, controller: cb3}}
  right: {{ip: 10.0.0.2, controller: e-series}}
hands:
  left: {{driver: sharpa_sdk, serial: SW-L-1}}
  right: {{driver: can, channel: rec_real, interface: virtual, motor_ids: [{ids}], reply_timeout_s: 0.05}}
cameras:
  serials: {{head: "111", left_wrist: "222", right_wrist: "333"}}
  width: 64
  height: 48
link:
  host: 127.0.0.1
  port: {port}
  key_file: link.key
  hold_after_s: 0.3
  stop_after_s: 1.5
"""


@pytest.fixture
def lab(tmp_path, monkeypatch):
    """A rig file and every device it names, faked at its library's boundary; the CLI's ``open_rig``
    reaches them (the rest of the command line runs as a lab runs it)."""
    rs = pytest.importorskip("pyrealsense2")
    import robots.real_rig as real_rig

    port = _free_udp_port()
    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text(textwrap.dedent(RIG.format(ids=", ".join(map(str, range(1, 23))), port=port)))
    generate_key(tmp_path / "link.key")
    ctls = {
        "10.0.0.1": FakeUrController(HOME[ARM_SLICES["left"]]),
        "10.0.0.2": FakeUrController(HOME[ARM_SLICES["right"]]),
    }
    peer = can.Bus(interface="virtual", channel="rec_real")
    node = MitActuatorNode(peer, {i: MitRanges() for i in range(1, 23)}).start()
    cams = {s: _software_camera(rs, s) for s in ("111", "222", "333")}
    backends = real_rig.RigBackends(
        rtde=rtde_factory(ctls), sharpa_sdk=FakeSharpaSdk(), realsense=lambda s: cams[s][0]
    )
    original = real_rig.open_rig
    monkeypatch.setattr(real_rig, "open_rig", lambda path, _b=None: original(path, backends))

    stop = threading.Event()
    unplugged: set[str] = set()  # serials whose camera stops delivering (a test pulls its cable)

    def cameras():  # the cameras deliver 30 frames a second, each with its hardware time stamp
        keep, n = [], 0
        while not stop.is_set():
            for serial, (_, sensor, prof) in cams.items():
                if serial not in unplugged:
                    _push(rs, sensor, prof, n, keep)
            keep = keep[-60:]
            n += 1
            time.sleep(1 / 30)

    threads = [threading.Thread(target=cameras, daemon=True)]
    for t in threads:
        t.start()
    yield rig_file, port, ctls, unplugged
    stop.set()
    for t in threads:
        t.join(2)
    node.stop()
    peer.shutdown()


def _operator_pc(port: int, key, done: threading.Event) -> threading.Thread:
    """The operator PC: the synthetic operator's frames and heartbeats, signed, to the rig host, until the
    session is over (``done``; at most a minute), however long this machine takes to run it."""

    def run():
        source = ScriptedOperator(
            lambda s, t: operator_motion(s, t)[0], lambda s, t: operator_motion(s, t)[1]
        )
        sender = StationLinkSender(key, ("127.0.0.1", port))
        with source:
            stream(source, sender, 120.0, duration_s=60.0, stop=done)
        sender.close()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def _check_servo_ticks(ep: dict, second: dict, ctls: dict) -> None:
    """Every servo tick of each arm (125 / 500 Hz) beside the frames: the controller's clock and the
    measured joints. The episode's own ticks, not the session's, and every servoJ the controller received
    between the first and the last of them has its sample (counted against the controller's log, not a
    nominal rate: a busy machine stretches the ticks).

    "Its own" is judged by order, not by a margin in ms (a busy machine stretches the time between a
    frame's observation and the drain after it): the first episode's ticks end before the second's first
    frame, the second's begin after the first's last frame, and neither reaches back a second before its
    own first frame (the ticks of the hold between them are dropped)."""
    t_first, t_last = int(ep["t_ns"][0]), int(ep["t_ns"][-1])
    for side, ip in (("left", "10.0.0.1"), ("right", "10.0.0.2")):
        servo = ep["arm_servo"][side]
        m = len(servo["t_ns"])
        assert servo["value"].shape == (m, 7) and m > 2 * len(ep["state"]), (side, m)
        t0, t1 = int(servo["t_ns"][0]), int(servo["t_ns"][-1])
        assert t_first - 1_000_000_000 < t0 < t_last and t_first < t1 < int(second["t_ns"][0]), side
        later = second["arm_servo"][side]["t_ns"]
        assert len(later) > 2 * len(second["state"]) and t_last < int(later[0]) and int(later[0]) > t1, side
        assert int(second["t_ns"][0]) - 1_000_000_000 < int(later[0]), side
        received = sum(t0 <= c[0] <= t1 for c in ctls[ip].named("servoJ"))
        assert abs(received - m) <= 2, (side, received, m)
        assert np.all(np.diff(servo["value"][:, 0]) >= 0) and np.all(np.diff(servo["t_ns"]) > 0)


def test_record_on_the_real_rig_then_inspect_and_export(lab, tmp_path, capsys, monkeypatch):
    import teleop.link_source as link_source

    rig_file, port, ctls, _ = lab
    receivers = []
    original = link_source.link_receiver_from_rig_file
    monkeypatch.setattr(link_source, "link_receiver_from_rig_file",
                        lambda *a: receivers.append(original(*a)) or receivers[-1])  # fmt: skip
    out = tmp_path / "episodes"
    done = threading.Event()
    pc = _operator_pc(port, load_key(tmp_path / "link.key"), done)
    time.sleep(0.3)  # the operator is streaming before the session opens, as in the lab
    rc = cli.main([
        "record", "--rig", "real", "--rig-file", str(rig_file), "--operator", "link", "--task", "stack_cup",
        "--episodes", "2", "--seconds", "2", "--auto", "--out", str(out),
    ])  # fmt: skip
    done.set()
    pc.join(5)
    log = capsys.readouterr()
    assert rc == 0, log.err[-2000:]
    files = sorted(out.glob("episode_*.h5"))
    assert len(files) == 2, log.out[-2000:]
    # one link receiver for the session (one replay window), stopped when the session ended
    assert len(receivers) == 1 and not receivers[0].running
    assert receivers[0].counters.frames > 300 and receivers[0].counters.stops == 0, log.out + log.err
    ep = load_episode(files[0])
    attrs, state, action = ep["attrs"], ep["state"], ep["action"]
    n = len(state)
    assert action.shape == (n, 56) and 50 <= n <= 61  # 2 s at 30 Hz (the last tick may end it)
    assert {c: ep["images"][c].shape for c in ep["images"]} == {
        c: (n, 48, 64, 3) for c in ("head", "left_wrist", "right_wrist")
    }
    rig = json.loads(attrs["rig"])
    assert rig["kind"] == "real" and rig["arms"]["left"]["controller"] == "cb3"
    assert rig["hands"]["right"]["channel"] == "rec_real" and "link:" in rig["rig_file_text"]
    assert rig["task_tracker"] is None
    assert attrs["task"] == "stack_cup" and "red cup" in attrs["instruction"]
    assert not attrs["success_known"]  # --auto on hardware: kept unjudged, never a made-up verdict
    # the devices' own clocks beside the host's: camera time stamps and frame numbers, controller time
    assert attrs["device_clocks"] and json.loads(attrs["image_device_t_domain"]) == ["hardware_clock"] * 3
    dev_t, numbers, ctl_t = ep["image_device_t_ms"], ep["image_frame_number"], ep["arm_controller_t_s"]
    assert dev_t.shape == numbers.shape == (n, 3) and ctl_t.shape == (n, 2)
    assert (
        np.all(dev_t >= 5000.0) and np.all(np.diff(numbers, axis=0) >= 0) and numbers[-1, 0] > numbers[0, 0]
    )
    assert np.all(np.isfinite(ctl_t)) and np.all(np.diff(ctl_t, axis=0) >= 0)
    _check_servo_ticks(ep, load_episode(files[1]), ctls)
    # the operator moved the rig: the right arm's commands followed the link's frames
    right = ARM_SLICES["right"]
    assert np.abs(action[:, right] - HOME[right]).max() > 1e-3
    assert np.all(np.isfinite(state))
    sent = ctls["10.0.0.2"].named("servoJ")
    assert sent and max(abs(c[2][0][0] - HOME[right][0]) for c in sent) > 1e-4

    check_inspect_and_export(out, tmp_path, capsys, "real")


def test_a_camera_that_stops_ends_the_episode_with_its_frames_kept(lab, tmp_path, capsys, monkeypatch):
    import recorder.episode_writer as episode_writer

    rig_file, port, ctls, unplugged = lab
    out = tmp_path / "episodes"
    done = threading.Event()
    pc = _operator_pc(port, load_key(tmp_path / "link.key"), done)
    time.sleep(0.3)
    # its cable is pulled once the episode holds 20 frames: counted, not timed (on this 2-core host the
    # fakes of every device share the recorder's cores, and a tick takes 100-150 ms, not 33)
    original = episode_writer.EpisodeWriter.add_frame

    def add_frame(self, *args, **kwargs):
        original(self, *args, **kwargs)
        if self.counts["frames"] >= 20:
            unplugged.add("111")

    monkeypatch.setattr(episode_writer.EpisodeWriter, "add_frame", add_frame)
    held_at_ns: list[int] = []  # when the rig's hold returned: every later servoJ is the frozen pose
    hold = RealRig.hold

    def timed_hold(self, reason, *args, **kwargs):
        hold(self, reason, *args, **kwargs)
        if "ended by an error" in reason:
            held_at_ns.append(time.monotonic_ns())

    monkeypatch.setattr(RealRig, "hold", timed_hold)
    rc = cli.main([
        "record", "--rig", "real", "--rig-file", str(rig_file), "--operator", "link",
        "--episodes", "1", "--seconds", "4", "--auto", "--out", str(out),
    ])  # fmt: skip
    done.set()
    pc.join(5)
    log = capsys.readouterr()
    assert rc == 2 and "camera stopped delivering frames: head (111)" in log.err, log.err[-2000:]
    (path,) = sorted(out.glob("episode_*.h5"))  # the frames before the fault are kept
    ep = load_episode(path, images=False)
    counts = json.loads(ep["attrs"]["counts"])
    assert "DeviceTimeoutError" in counts["ended_by_fault"] and 20 <= len(ep["state"]) < 90, log.out
    assert not ep["attrs"]["success_known"]
    # the rig held at the fault, while the episode was saved: from the hold on, every set point is the
    # one it froze at. Judged by the hold's time, not by a count of the last set points: how many servo
    # ticks fit between the hold and the close depends on the host's load (4 under two busy cores).
    assert held_at_ns, "the rig never held at the fault"
    for ctl in ctls.values():
        calls = ctl.named("servoJ")
        before = [np.asarray(c[2][0]) for c in calls if c[0] <= held_at_ns[0]]
        after = [np.asarray(c[2][0]) for c in calls if c[0] > held_at_ns[0]]
        assert len(before) > 5 and after, (len(before), len(after))
        assert all(np.array_equal(q, before[-1]) for q in after)


def test_scripted_operator_is_refused_on_hardware(tmp_path, capsys):
    rc = cli.main(["record", "--rig", "real", "--rig-file", str(tmp_path / "r.yaml"), "--out", str(tmp_path)])
    assert rc == 2 and "simulated rig only" in capsys.readouterr().err
