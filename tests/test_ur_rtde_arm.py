"""The UR5 driver against ur-rtde's documented Python API (faked controller; names checked against the real
package's pybind signatures where ur-rtde is installed)."""

import re
import time

import numpy as np
import pytest
from hardware_fakes import FakeRTDEControl, FakeRTDEReceive, FakeUrController, rtde_factory

from robots.errors import DeviceError, SafetyStopError
from robots.rig_description import home_configuration
from robots.ur_rtde_arm import UrArm, UrServoConfig

HOME = home_configuration()[:6]


def _arm(cfg=None, q0=HOME):
    ctl = FakeUrController(q0)
    arm = UrArm(
        "left", "10.0.0.1", cfg or UrServoConfig(controller="cb3"), connect=rtde_factory({"10.0.0.1": ctl})
    )
    return arm.start(), ctl


def _wait(pred, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


@pytest.mark.parametrize(
    ("cls", "real"),
    [
        (FakeRTDEControl, "rtde_control.RTDEControlInterface"),
        (FakeRTDEReceive, "rtde_receive.RTDEReceiveInterface"),
    ],
)
def test_fakes_match_the_real_ur_rtde_signatures(cls, real):
    mod_name, cls_name = real.split(".")
    mod = pytest.importorskip(mod_name)
    real_cls = getattr(mod, cls_name)
    used = [n for n in vars(cls) if not n.startswith("_")]
    for name in used:
        assert hasattr(real_cls, name), f"ur-rtde has no {cls_name}.{name}"
        doc = getattr(real_cls, name).__doc__.splitlines()[0]
        sig = re.match(rf"{name}\(self: [\w.]+(.*)\) ->", doc)
        n_real = 0 if not sig or not sig.group(1).strip(", ") else sig.group(1).count(":")
        import inspect

        n_fake = len(inspect.signature(getattr(cls, name)).parameters) - 1
        assert n_fake == n_real, f"{name}: fake takes {n_fake} args, ur-rtde {n_real} ({doc})"


def test_servo_rate_interpolation_and_parameters():
    cfg = UrServoConfig(controller="cb3", lookahead_time=0.05, gain=500, max_joint_velocity=3.0)
    arm, ctl = _arm(cfg)
    target = HOME + 0.05
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:  # a 30 Hz command stream
        arm.set_target(target)
        time.sleep(1 / 30)
    arm.close()
    calls = ctl.named("servoJ")
    t = np.array([c[0] for c in calls]) * 1e-9
    median_period = np.median(np.diff(t))
    assert 1 / 125 * 0.7 < median_period < 1 / 125 * 1.6  # the controller's rate, generous margins
    q, _speed, _acc, dt, look, gain = calls[-1][2]
    assert (dt, look, gain) == (pytest.approx(1 / 125), 0.05, 500)
    assert np.allclose(q, target, atol=1e-9)
    qs = np.array([c[2][0] for c in calls])
    steps = np.abs(np.diff(qs, axis=0)).max(axis=1)
    assert steps.max() < 0.05 / 2  # interpolated: no single tick takes the whole 0.05 rad step
    assert ctl.named("servoStop") and ctl.named("stopScript")


def test_velocity_limit_applied_each_tick():
    cfg = UrServoConfig(controller="e-series", max_joint_velocity=0.2)
    arm, ctl = _arm(cfg)
    for _ in range(10):
        arm.set_target(HOME + 0.5)
        time.sleep(1 / 30)
    arm.close()
    qs = np.array([c[2][0] for c in ctl.named("servoJ")])
    assert np.abs(np.diff(qs, axis=0)).max() <= 0.2 / 500 + 1e-9
    assert arm.counters.velocity_limited > 0


def test_workspace_box_refuses_and_holds():
    arm, ctl = _arm()
    p0 = arm.flange_position(HOME)
    cfg = UrServoConfig(controller="cb3", workspace_min=tuple(p0 - 0.02), workspace_max=tuple(p0 + 0.02))
    arm.close()
    arm, ctl = _arm(cfg)
    for _ in range(15):
        arm.set_target(HOME + np.array([0.0, -0.3, 0.3, 0.0, 0.0, 0.0]))
        time.sleep(1 / 30)
    arm.close()
    qs = [np.asarray(c[2][0]) for c in ctl.named("servoJ")]
    assert all(arm.in_workspace(q) for q in qs)
    assert arm.counters.workspace_refused > 0


def test_deadman_holds_then_stops():
    cfg = UrServoConfig(controller="cb3", hold_after_s=0.1, stop_after_s=0.4)
    arm, ctl = _arm(cfg)
    arm.set_target(HOME + 0.01)
    assert _wait(lambda: arm.stopped_reason is not None)
    assert "deadman" in arm.stopped_reason and arm.counters.deadman_holds == 1
    t_last_target = ctl.named("servoJ")[0][0]
    stop_t = ctl.named("servoStop")[0][0]
    assert 0.3 < (stop_t - t_last_target) * 1e-9 < 2.0  # ordering with a generous margin, not a timing test
    held = [c[2][0] for c in ctl.named("servoJ") if c[0] > t_last_target + 0.15e9]
    assert held and all(np.allclose(q, held[0]) for q in held)  # holding: the same set point
    assert not [c for c in ctl.named("servoJ") if c[0] > stop_t]  # nothing after the stop
    with pytest.raises(SafetyStopError, match="deadman"):
        arm.set_target(HOME)
    arm.rearm()
    assert ctl.named("reuploadScript") and arm.stopped_reason is None
    arm.close()


def test_protective_stop_stops_streaming_and_is_surfaced():
    arm, ctl = _arm()
    arm.set_target(HOME)
    ctl.protective_stop = True
    assert _wait(lambda: arm.stopped_reason is not None)
    n = len(ctl.named("servoJ"))
    time.sleep(0.05)
    assert len(ctl.named("servoJ")) == n
    with pytest.raises(SafetyStopError, match="protective stop"):
        arm.set_target(HOME)
    with pytest.raises(SafetyStopError, match="protective"):
        arm.rearm()  # not cleared on the pendant yet
    ctl.protective_stop = False
    arm.rearm()
    arm.set_target(HOME)
    arm.close()


def test_emergency_stop_at_start_refuses():
    ctl = FakeUrController(HOME)
    ctl.emergency_stop = True
    arm = UrArm("left", "10.0.0.1", connect=rtde_factory({"10.0.0.1": ctl}))
    with pytest.raises(SafetyStopError, match="emergency stop"):
        arm.start()


def test_external_hold_ignores_targets():
    arm, _ = _arm()
    arm.hold("link silent")
    for _ in range(5):
        arm.set_target(HOME + 0.1)
        time.sleep(1 / 30)
    assert np.allclose(arm.q_sent, HOME)
    arm.resume()
    arm.close()


def test_config_errors_name_the_value():
    with pytest.raises(ValueError, match="lookahead_time"):
        UrServoConfig(lookahead_time=0.5)
    with pytest.raises(ValueError, match="controller"):
        UrServoConfig(controller="cb2")
    with pytest.raises(ValueError, match="hold_after_s"):
        UrServoConfig(hold_after_s=1.0, stop_after_s=0.5)


def _after(ctl, name, t_ns):
    return [c for c in ctl.named(name) if c[0] > t_ns]


def test_a_fault_in_the_servo_thread_latches_a_stop():
    arm, ctl = _arm()
    arm.set_target(HOME)
    ctl.servoj_error = RuntimeError("RTDE control script was stopped")
    assert _wait(lambda: arm.stopped_reason is not None)
    assert "servo thread failed: RuntimeError" in arm.stopped_reason
    assert ctl.named("servoStop") and not _after(ctl, "servoJ", ctl.named("servoStop")[0][0])
    with pytest.raises(SafetyStopError, match="servo thread failed"):
        arm.set_target(HOME)
    arm.close()


def test_servoj_refused_latches_a_stop():
    arm, ctl = _arm()
    arm.set_target(HOME)
    assert _wait(lambda: len(ctl.named("servoJ")) > 3)
    ctl.script_running = False  # the control script ended (stopped from the pendant, say)
    assert _wait(lambda: arm.stopped_reason is not None)
    assert "servoJ refused" in arm.stopped_reason and "not running" in arm.stopped_reason
    refused = ctl.named("servoJ")[-1][0]
    time.sleep(0.05)
    assert not _after(ctl, "servoJ", refused)  # nothing after the refusal
    arm.close()


@pytest.mark.parametrize(
    ("flag", "name"),
    [("safeguard_stop", "safeguard stop"), ("reduced_mode", "reduced mode"),
     ("violation", "safety violation"), ("fault", "safety fault")],
)  # fmt: skip
def test_every_safety_status_bit_stops_the_stream(flag, name):
    arm, ctl = _arm()
    arm.set_target(HOME)
    setattr(ctl, flag, True)
    assert _wait(lambda: arm.stopped_reason is not None)
    assert name in arm.stopped_reason
    n = len(ctl.named("servoJ"))
    time.sleep(0.05)
    assert len(ctl.named("servoJ")) == n
    with pytest.raises(SafetyStopError, match=name):
        arm.rearm()  # not cleared yet
    setattr(ctl, flag, False)
    arm.rearm()
    arm.set_target(HOME)
    assert _wait(lambda: len(ctl.named("servoJ")) > n)
    arm.close()


def test_a_hung_host_is_stopped_by_the_controller_watchdog():
    arm, ctl = _arm(UrServoConfig(controller="cb3", watchdog_min_hz=10.0))
    assert ctl.named("setWatchdog") and ctl.named("setWatchdog")[0][2] == (10.0,)
    arm.set_target(HOME)
    assert _wait(lambda: len(ctl.named("servoJ")) > 3) and not ctl.watchdog_tripped
    ctl.hang.set()  # the host stops in the middle of its servo loop
    time.sleep(0.3)
    assert not ctl.program_running() and ctl.watchdog_tripped  # the controller stopped the arm itself
    ctl.hang.clear()  # the host wakes up: its next set point is refused, and the stop latches
    assert _wait(lambda: arm.stopped_reason is not None)
    assert "not running" in arm.stopped_reason
    assert arm.counters.overruns >= 1 and arm.counters.max_period_s > 0.25  # the hang, period to period
    arm.close()


def test_a_stop_from_another_thread_is_sent_by_the_servo_thread():
    arm, ctl = _arm()
    arm.set_target(HOME + 0.01)
    assert _wait(lambda: len(ctl.named("servoJ")) > 3)
    arm.stop("operator link: no heartbeat")  # from this (the link's) thread
    assert _wait(lambda: ctl.named("servoStop"))
    assert ctl.stop_threads == ["UrArm-left"]
    assert not _after(ctl, "servoJ", ctl.named("servoStop")[0][0])
    arm.close()


def test_start_refuses_a_flange_outside_the_workspace_box():
    arm, _ = _arm()
    p0 = arm.flange_position(HOME)
    arm.close()
    cfg = UrServoConfig(controller="cb3", workspace_min=tuple(p0 + 0.05), workspace_max=tuple(p0 + 0.5))
    ctl = FakeUrController(HOME)
    arm = UrArm("left", "10.0.0.1", cfg, connect=rtde_factory({"10.0.0.1": ctl}))
    with pytest.raises(DeviceError, match="outside the workspace box"):
        arm.start()
    assert not ctl.named("servoJ")


def test_the_fake_refuses_what_ur_rtde_refuses():
    ctl = FakeUrController(HOME)
    control, _ = rtde_factory({"10.0.0.1": ctl})("10.0.0.1", 125.0)
    with pytest.raises(ValueError, match="lookahead_time"):
        control.servoJ(HOME.tolist(), 0.0, 0.0, 0.008, 0.5, 300.0)
    with pytest.raises(ValueError, match="gain"):
        control.servoJ(HOME.tolist(), 0.0, 0.0, 0.008, 0.1, 50.0)
    ctl.script_running = False
    assert control.servoJ(HOME.tolist(), 0.0, 0.0, 0.008, 0.1, 300.0) is False
