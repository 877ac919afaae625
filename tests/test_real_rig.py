"""RealRig from a rig file: faked UR controllers and Sharpa SDK at their API boundary, a CAN hand on the
virtual bus with simulated actuators, and RealSense software devices through the real librealsense."""

import json
import textwrap
import time

import can
import numpy as np
import pytest
from hardware_fakes import FakeSharpaSdk, FakeUrController, rtde_factory

from robots.errors import SafetyStopError
from robots.layout import ARM_SLICES, HAND_SLICES
from robots.mit_protocol import MitRanges
from robots.mit_sim_node import MitActuatorNode
from robots.real_rig import RigBackends, open_rig
from robots.rig_description import home_configuration
from robots.rig_file import load_rig_file
from robots.sharpa_hand import HandFaultError

HOME = home_configuration()
W, H = 64, 48

# deadman times longer than the lab's defaults (0.1 / 0.5 s): on a loaded 2-core host the fakes' threads
# can stall a command path for over half a second, which stopped the evaluator test's right arm. The CAN
# hand's reply timeout is the test's too, not the lab's (5 ms): the fake actuators answer from a Python
# thread, which a loaded machine can keep off the CPU for tens of milliseconds
RIG_YAML = """
fps: 30
arms:
  left: {ip: 10.0.0.1, controller: cb3, hold_after_s: 0.2, stop_after_s: 1.2}
  right: {ip: 10.0.0.2, controller: e-series, hold_after_s: 0.2, stop_after_s: 1.5}
hands:
  left: {driver: sharpa_sdk, serial: SW-L-1}
  right: {driver: can, channel: rr_test, interface: virtual, motor_ids: [IDS], reply_timeout_s: 0.05}
cameras:
  serials: {head: "111", left_wrist: "222", right_wrist: "333"}
  width: WIDTH
  height: HEIGHT
"""
RIG_YAML = RIG_YAML.replace("IDS", ", ".join(str(i) for i in range(1, 23)))
RIG_YAML = RIG_YAML.replace("WIDTH", str(W)).replace("HEIGHT", str(H))


def _software_camera(rs, serial):
    dev = rs.software_device()
    sensor = dev.add_sensor("RGB Camera")
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp = rs.stream.color, 0, 0, W, H, 30, 3
    vs.fmt = rs.format.rgb8
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = W, H, 50.0, 50.0, W / 2, H / 2
    vs.intrinsics = intr
    profile = sensor.add_video_stream(vs)
    dev.register_info(rs.camera_info.serial_number, serial)
    return dev, sensor, profile


def _push(rs, sensor, profile, n, keep):
    f = rs.software_video_frame()
    img = np.full((H, W, 3), n % 256, np.uint8)
    keep.append(img)  # librealsense reads the buffer later
    f.pixels, f.bpp, f.stride = img, 3, W * 3
    f.timestamp, f.domain, f.frame_number = 5000.0 + n * 33.3, rs.timestamp_domain.hardware_clock, n
    f.profile = profile.as_video_stream_profile()
    sensor.on_video_frame(f)


@pytest.fixture
def rig(tmp_path):
    rs = pytest.importorskip("pyrealsense2")
    path = tmp_path / "rig.yaml"
    path.write_text(textwrap.dedent(RIG_YAML))
    ctls = {
        "10.0.0.1": FakeUrController(HOME[ARM_SLICES["left"]]),
        "10.0.0.2": FakeUrController(HOME[ARM_SLICES["right"]]),
    }
    sdk = FakeSharpaSdk()
    peer = can.Bus(interface="virtual", channel="rr_test")
    node = MitActuatorNode(peer, {i: MitRanges() for i in range(1, 23)}).start()
    cams = {s: _software_camera(rs, s) for s in ("111", "222", "333")}
    backends = RigBackends(rtde=rtde_factory(ctls), sharpa_sdk=sdk, realsense=lambda s: cams[s][0])
    r = open_rig(path, backends)
    assert r.holding_reason is not None  # an opened rig is held until a session starts
    r.resume()  # these tests are the session
    yield r, ctls, sdk, node, cams, rs
    r.close()
    node.stop()
    peer.shutdown()


def test_rig_file_errors_name_the_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("arms:\n  left: {ip: 1.2.3.4, lookahed_time: 0.1}\n")
    with pytest.raises(ValueError, match=r"arms.left: unknown keys \['lookahed_time'\]"):
        load_rig_file(p)
    p.write_text("hands:\n  left: {driver: can, channel: can0, motor_ids: [1, 2]}\n")
    with pytest.raises(ValueError, match="22 distinct motor_ids"):
        load_rig_file(p)
    p.write_text("cameras:\n  serials: {head: '1', left_wrist: '1'}\n")
    with pytest.raises(ValueError, match="distinct serials"):
        load_rig_file(p)


def test_example_rig_file_loads():
    from pathlib import Path

    rf = load_rig_file(Path(__file__).parents[1] / "docs" / "example_rig.yaml")
    assert set(rf.arms) == {"left", "right"} and rf.cameras is not None and rf.link is not None


def test_command_observe_and_hold(rig):
    r, _, sdk, _, cams, rs = rig
    obs = r.reset()
    np.testing.assert_allclose(obs.q[ARM_SLICES["left"]], HOME[ARM_SLICES["left"]])
    assert sdk.devices["left"].mode == "position"
    keep = []
    target = obs.q.copy()
    target[HAND_SLICES["left"]] += 0.2
    target[HAND_SLICES["right"]] = np.clip(
        target[HAND_SLICES["right"]] + 0.1, r.limits.lower[34:56], r.limits.upper[34:56]
    )
    target[ARM_SLICES["left"]] += 0.02
    for k in range(20):
        for s, (_, sensor, prof) in cams.items():
            _push(rs, sensor, prof, k if s != "222" or k % 5 else k + 1, keep)  # camera 222 skips numbers
        r.command(target)
        r.step()
    obs = r.observe()
    np.testing.assert_allclose(obs.q[HAND_SLICES["left"]], target[HAND_SLICES["left"]], atol=1e-9)
    np.testing.assert_allclose(obs.q[HAND_SLICES["right"]], target[HAND_SLICES["right"]], atol=0.03)
    np.testing.assert_allclose(obs.q[ARM_SLICES["left"]], target[ARM_SLICES["left"]], atol=1e-6)
    assert set(obs.images) == {"head", "left_wrist", "right_wrist"} and obs.images["head"].shape == (H, W, 3)
    assert obs.image_device_t_domain["head"] == "hardware_clock" and obs.image_device_t_ms["head"] > 5000
    assert (
        r.status()["cameras"]["left_wrist"]["dropped"] > 0 and r.status()["cameras"]["head"]["dropped"] == 0
    )
    assert np.all(np.isfinite(obs.pose_base_wrist["left"])) and obs.p_wrist_fingertips["right"].shape == (
        5,
        3,
    )
    r.hold("test")
    q_hold = r.observe().target
    r.command(q_hold + 0.05)
    np.testing.assert_allclose(r.observe().target, q_hold)
    r.resume()


def test_hand_targets_are_rate_capped_and_the_newest_goes_out_on_step(rig):
    """Commands faster than the hand rate (sample-driven retargeting) never flood the hand's bus."""
    r, _, sdk, _, _, _ = rig
    obs = r.reset()
    dev = sdk.devices["left"]
    dev.sent.clear()
    t0 = time.monotonic()
    for k in range(200):  # commands as fast as they come; the cap is judged on the time they took
        target = obs.q.copy()
        target[HAND_SLICES["left"]] += 0.001 * (k % 10)
        r.command(target)
    elapsed = time.monotonic() - t0
    assert len(dev.sent) <= elapsed / r.hand_period_s + 1, (elapsed, len(dev.sent))
    assert len(dev.sent) < 200  # the commands between two hand periods went out as one
    r.step()
    np.testing.assert_allclose(dev.sent[-1], target[HAND_SLICES["left"]])  # the newest, not a stale one


def test_stop_latches_and_hand_fault_surfaces(rig):
    r, ctls, sdk, *_ = rig
    r.reset()
    r.stop("operator link: no heartbeat")
    end = time.monotonic() + 2.0  # the servo thread sends it, on its next tick
    while time.monotonic() < end and not ctls["10.0.0.1"].named("servoStop"):
        time.sleep(0.005)
    assert ctls["10.0.0.1"].named("servoStop")
    with pytest.raises(SafetyStopError, match="no heartbeat"):
        r.command(r.observe().q)
    r.rearm()
    sdk.devices["left"].fault_codes.append(0x21)
    with pytest.raises(HandFaultError, match="33: over-temperature"):
        r.command(r.observe().q)
    assert r.status()["left_hand"]["faults"][0]["code"] == 0x21


def test_deadman_stops_when_the_caller_goes_silent(rig):
    r, *_ = rig
    r.command(r.reset().q)
    end = time.monotonic() + 3
    while time.monotonic() < end and r.arms["left"].stopped_reason is None:
        time.sleep(0.01)
    assert "deadman" in r.arms["left"].stopped_reason


def test_operator_judged_evaluation_on_the_real_rig(rig, tmp_path):
    """lima eval --rig real: the policy's chunks reach the arms, the operator's verdicts latch in order."""
    from workflows.eval_policy import EvalPolicy
    from workflows.evaluate import EvalConfig
    from workflows.evaluate_real import evaluate_on_rig

    r, ctls, *_ = rig

    class Nudge(EvalPolicy):  # a test double at the evaluator's policy boundary
        name = "nudge"

        def reset(self, seed, instruction):
            self.calls, self.instruction = 0, instruction

        def act(self, observation):
            self.calls += 1
            chunk = np.repeat(observation.q[None], 4, axis=0)
            chunk[:, ARM_SLICES["right"].start] += 0.002 * np.arange(1, 5)
            return chunk

    verdicts = [({"grasp_cup": True, "stack_cup": True}, True)]
    verdicts.append(({"grasp_cup": False, "stack_cup": True}, False))
    asked = []

    def judge(trial, stages):
        asked.append((trial, stages))
        return verdicts[trial]

    cfg = EvalConfig(task="stack_cup", trials=2, max_seconds=0.4, execute_steps=4, video_trials=0)
    rep = evaluate_on_rig(r, lambda _rig: Nudge(), tmp_path, cfg, judge=judge, log=lambda m: None)
    assert asked == [(0, ("grasp_cup", "stack_cup")), (1, ("grasp_cup", "stack_cup"))]
    assert [t.steps for t in rep.trials] == [12, 12], [t.notes for t in rep.trials]  # a fault says why
    # P2 without P1 does not count: the second trial reached nothing
    assert rep.trials[1].stages == {"grasp_cup": False, "stack_cup": False} and rep.trials[1].progress == 0
    assert rep.success_rate == 0.5 and rep.progress_success_rate == 0.5
    sent = ctls["10.0.0.2"].named("servoJ")
    assert sent, "no servoJ reached the right arm"
    q_right0 = HOME[ARM_SLICES["right"]][0]
    assert max(c[2][0][0] for c in sent) > q_right0 + 1e-4  # the nudge arrived at the controller
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["config"]["rig"] == "real" and doc["summary"]["SR"] == 0.5


def test_commands_and_holds_from_two_threads_never_overlap_on_a_bus(rig, monkeypatch):
    """The sample-driven retarget thread commands while the link's thread holds and resumes: each CAN
    exchange (22 requests, 22 replies) must finish before the next starts."""
    import threading

    from robots.can_mit import MitMotorBus

    inside, overlaps = [0], [0]
    guard = threading.Lock()
    original = MitMotorBus._exchange

    def exchange(self, frames):
        with guard:
            inside[0] += 1
            overlaps[0] += inside[0] > 1
        try:
            return original(self, frames)
        finally:
            with guard:
                inside[0] -= 1

    monkeypatch.setattr(MitMotorBus, "_exchange", exchange)
    r = rig[0]
    q = r.reset().q
    stop = threading.Event()
    errors, cycles = [], [0]

    def link():
        while not stop.is_set():
            try:
                r.hold("operator link: no heartbeat", by="link")
                r.resume(by="link")
                cycles[0] += 1
            except Exception as exc:  # any fault here is the finding
                errors.append(exc)

    t = threading.Thread(target=link)
    t.start()
    # counted, not timed: both threads go on until each has done 30 rounds (30 commands, 30 hold and
    # resume cycles; a busy machine only makes that take longer); the deadline only keeps a hung bus from
    # hanging the suite
    deadline = time.monotonic() + 60.0
    n = 0
    while (n < 30 or cycles[0] < 30) and time.monotonic() < deadline and not errors:
        r.command(q)
        r.hand_period_s = 0.0  # every command goes out: the worst case for the bus
        n += 1
    stop.set()
    t.join(2)
    assert not errors and overlaps[0] == 0 and n >= 30 and cycles[0] >= 30, (errors, overlaps, n, cycles)


def test_a_judge_slower_than_the_deadman_leaves_the_rig_holding_not_stopped(rig, tmp_path):
    """lima eval --rig real: loading the policy, its first call and the operator's answer each take longer
    than the arm's deadman allows; the rig holds through all three and never stops."""
    from workflows.eval_policy import EvalPolicy
    from workflows.evaluate import EvalConfig
    from workflows.evaluate_real import evaluate_on_rig

    r, ctls, *_ = rig

    class Still(EvalPolicy):  # a test double at the evaluator's policy boundary
        name = "still"

        def reset(self, seed, instruction):
            self.first = True

        def act(self, observation):
            if self.first:  # a first call that warms up for longer than the deadman, too
                time.sleep(1.0)
                self.first = False
            return np.repeat(observation.q[None], 4, axis=0)

    def slow_judge(trial, stages):
        time.sleep(1.2)  # left arm: stop_after_s 0.8; right: 0.5
        return {}, False

    cfg = EvalConfig(task="stack_cup", trials=2, max_seconds=0.4, execute_steps=4, video_trials=0)

    def slow_load(_rig):  # loading a checkpoint takes longer than the deadman as well
        time.sleep(1.0)
        return Still()

    rep = evaluate_on_rig(r, slow_load, tmp_path, cfg, judge=slow_judge, log=lambda m: None)
    assert [t.steps for t in rep.trials] == [12, 12] and not any(t.notes for t in rep.trials)
    assert all(a.stopped_reason is None for a in r.arms.values()), [a.stopped_reason for a in r.arms.values()]
    assert not any(c.named("servoStop") for c in ctls.values())
