"""The scripted operator drives SimRig through the retargeter: target wrist poses are reached."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.operator_frame import SIDES
from retarget.retargeter import Retargeter
from robots.rotations import axis_angle_to_matrix, matrix_to_quat, quat_to_matrix, rpy_to_matrix
from robots.sim_rig import SimRig
from teleop.loop import TeleopLoop
from teleop.sources import ReplayOperator, ScriptedOperator
from teleop.synthetic_operator import write_session

START = {"left": np.array([0.3, 0.25, 1.0]), "right": np.array([0.3, -0.25, 1.0])}
R0 = rpy_to_matrix([np.pi, 0, 0])
DELTA_P = {"left": np.array([0.05, 0.04, -0.06]), "right": np.array([0.07, -0.03, 0.05])}
DELTA_R = {"left": rpy_to_matrix([0.0, 0.25, 0.2]), "right": rpy_to_matrix([-0.2, 0.0, 0.3])}


def _smooth(t: float, T: float = 2.0) -> float:
    s = min(max(t / T, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def _wrist(side: str, t: float) -> np.ndarray:
    s = _smooth(t - 0.5)  # hold still for half a second (the clutch anchors), then move
    axis_angle = DELTA_R[side]
    # interpolate the rotation by scaling its rotation vector
    w, x, y, z = matrix_to_quat(axis_angle)
    angle = 2 * np.arccos(np.clip(w, -1, 1))
    axis = np.array([x, y, z]) / (np.sin(angle / 2) + 1e-12)
    R = axis_angle_to_matrix(axis, s * angle) @ R0
    return np.r_[START[side] + s * DELTA_P[side], matrix_to_quat(R)]


def _glove(side: str, t: float) -> np.ndarray:
    return np.full(20, 40.0 * _smooth(t - 0.5))


def test_scripted_operator_reaches_target_wrist_poses():
    with SimRig(render=False, task=None) as rig:
        start = rig.observe()
        op = ScriptedOperator(_wrist, _glove, tracker_hz=120, glove_hz=90)
        loop = TeleopLoop(rig, op, Retargeter(), realtime=False)
        stats = loop.run(120)  # 4 s
        end = rig.observe()
    assert stats.arm_hold_ticks == 0 and stats.hand_hold_ticks == 0
    for side in SIDES:
        p0, p1 = start.pose_base_wrist[side][:3], end.pose_base_wrist[side][:3]
        np.testing.assert_allclose(p1 - p0, DELTA_P[side], atol=0.004)
        # the operator's rotation (in the rig frame) is applied to the robot's wrist
        R_start, R_end = (
            quat_to_matrix(start.pose_base_wrist[side][3:]),
            quat_to_matrix(end.pose_base_wrist[side][3:]),
        )
        R_op = DELTA_R[side]
        err = np.arccos(np.clip((np.trace((R_end @ R_start.T).T @ R_op) - 1) / 2, -1, 1))
        assert np.rad2deg(err) < 2.0, f"{side}: wrist rotation off by {np.rad2deg(err):.2f} deg"
        assert end.q[12 + (0 if side == "left" else 22) + 5] > 0.3  # index MCP flexed with the glove


def test_replayed_recording_goes_through_the_same_path(tmp_path):
    rec = write_session(tmp_path / "s.jsonl", seconds=2.0)
    with SimRig(render=False, task=None) as rig:
        op = ReplayOperator(rec)
        loop = TeleopLoop(rig, op, Retargeter(), realtime=False)
        q0 = rig.observe().q
        stats = loop.run(60)
        q1 = rig.observe().q
    assert stats.ticks == 60 and stats.arm_hold_ticks == 0
    assert op.state.samples["wrist_left"] > 200 and op.state.samples["glove_right"] > 150
    assert np.abs(q1 - q0).max() > 0.05


def test_realtime_loop_never_waits_on_a_silent_device():
    """A source that never delivers: the loop keeps its rate and the rig holds."""

    class Silent(ScriptedOperator):
        def _publish_until(self, t_rel_ns: int, t0_ns: int) -> int:
            return 10_000_000

    with SimRig(render=False, task=None) as rig:
        q0 = rig.observe().q
        op = Silent(_wrist, _glove).start()
        try:
            loop = TeleopLoop(rig, op, Retargeter(), realtime=True)
            stats = loop.run(15)
        finally:
            op.stop()
        np.testing.assert_allclose(rig.observe().q, q0, atol=2e-3)
    assert stats.arm_hold_ticks == 15 and stats.achieved_fps == pytest.approx(30, rel=0.15)


def test_sample_driven_retargeting_commands_every_sample_within_speed_limits(tmp_path):
    """retarget_on='sample': a command per sample burst, not per tick, and the joints' speed limits hold."""
    path = write_session(tmp_path / "live.jsonl", seconds=3.0, tracker_hz=250, glove_hz=120)
    rt = Retargeter()
    calls: list[tuple[float | None, np.ndarray]] = []
    step = rt.step

    def recording_step(frame, now_ns=None, dt_s=None):
        res = step(frame, now_ns=now_ns, dt_s=dt_s)
        calls.append((dt_s, res.command))
        return res

    rt.step = recording_step  # type: ignore[method-assign]
    with SimRig(render=False, task=None) as rig:
        q0 = rig.observe().q
        op = ReplayOperator(path).start()
        try:
            loop = TeleopLoop(rig, op, rt, realtime=True, retarget_on="sample")
            stats = loop.run(60)
        finally:
            op.stop()
        q1 = rig.observe().q
    assert stats.ticks == 60 and stats.retargeted_frames == len(calls) > 2 * stats.ticks
    assert len(stats.latency_ns) > 2 * stats.ticks  # one latency per frame that carried a new sample
    assert np.abs(q1 - q0).max() > 0.02  # the rig followed the operator
    for (dt, cmd), (_, prev) in zip(calls[1:], calls[:-1], strict=True):
        limit = rt.max_step * (1.0 if dt is None else min(1.0, dt / rt.period))
        assert np.all(np.abs(cmd - prev) <= limit + 1e-9)


def test_sample_driven_retargeting_needs_a_real_time_loop():
    with SimRig(render=False, task=None) as rig:
        with pytest.raises(ValueError, match="realtime"):
            TeleopLoop(
                rig, ScriptedOperator(_wrist, _glove), Retargeter(), realtime=False, retarget_on="sample"
            )
        with pytest.raises(ValueError, match="retarget_on"):
            TeleopLoop(rig, ScriptedOperator(_wrist, _glove), Retargeter(), retarget_on="sometimes")
