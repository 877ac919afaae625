"""The compiled frame kernel is the components composed: same commands, same holds, same pinches.

``reference_step`` below is the retargeter's per-frame algorithm written out in Python on the
component classes (sample guards, One-Euro filters, wrist IK, glove map, pinch refiner); the kernel
must agree with it frame by frame, on clean input and through every kind of hold.
"""

from __future__ import annotations

import numpy as np
import pytest

from retarget.frame_kernel import _view1, _view2, _view5, pack_config
from retarget.hand_map import HandRetargeter
from retarget.input_guard import SampleGuard
from retarget.one_euro import OneEuroFilter
from retarget.operator_frame import SIDES, OperatorFrame
from retarget.pinch import PinchRefiner
from retarget.retargeter import RetargetConfig, Retargeter
from retarget.wrist_ik import WristIK, WristIKConfig
from robots.errors import ConfigError
from robots.layout import ARM_SLICES, HAND_SLICES, joint_limits
from robots.rig_description import home_configuration
from robots.rotations import quat_to_matrix
from teleop.sources import frames_from_recording
from teleop.synthetic_operator import write_calibration_session, write_session
from workflows.retarget_cli import calibrator_from_recording


class ReferenceRetargeter:
    """The per-frame algorithm on the component classes, one Python step at a time."""

    def __init__(self, profile, config: RetargetConfig):
        self.profile, period = profile, 1.0 / config.fps
        self.ik = {s: WristIK(s, config=WristIKConfig(dt=period)) for s in SIDES}
        self.hands = {s: HandRetargeter(s, profile.hands[s]) for s in SIDES}
        poses = profile.pinch_poses
        self.pinch = {
            s: PinchRefiner(
                s, config.pinch, {f: self.hands[s].normalize(v) for f, v in poses.items()} if poses else None
            )
            for s in SIDES
        }
        self.wg = {s: SampleGuard("wrist", config.guard) for s in SIDES}
        self.gg = {s: SampleGuard("glove", config.guard) for s in SIDES}
        self.wf, self.gf = OneEuroFilter(config.wrist_filter), OneEuroFilter(config.glove_filter)
        lim = joint_limits()
        self.lower, self.upper = lim.lower, lim.upper
        self.max_step = lim.velocity * config.velocity_scale * period
        self.anchor: dict = dict.fromkeys(SIDES)
        self.t0 = None

    def reset(self, q):
        self.command = q.copy()

    def step(self, frame: OperatorFrame, now_ns: int) -> tuple[np.ndarray, dict[str, tuple[str, str]]]:
        self.t0 = now_ns if self.t0 is None else self.t0
        t_s = (now_ns - self.t0) * 1e-9
        target, holds = self.command.copy(), {s: ["", ""] for s in SIDES}
        wrist_in, accepted = np.full(14, np.nan), []
        for i, s in enumerate(SIDES):
            pose, why = self.wg[s].check(
                frame.wrist_pose[s], frame.wrist_valid[s], frame.wrist_t_ns[s], now_ns
            )
            if pose is not None and not frame.engaged:
                pose, why = None, "disengaged"
            if pose is None:
                holds[s][0], self.anchor[s] = why, None
                continue
            last = self.wf.state.x
            if (
                self.wf.meta[0]
                and last[7 * i + 3] == last[7 * i + 3]
                and last[7 * i + 3 : 7 * i + 7] @ pose[3:] < 0
            ):
                pose[3:] = -pose[3:]
            wrist_in[7 * i : 7 * i + 7] = pose
            accepted.append((i, s))
        if accepted:
            wrist = self.wf(wrist_in, t_s)
            for i, s in accepted:
                pose = wrist[7 * i : 7 * i + 7]
                T_op = np.eye(4)
                T_op[:3, :3] = self.profile.R_rig_tracking @ quat_to_matrix(pose[3:])
                T_op[:3, 3] = self.profile.R_rig_tracking @ pose[:3]
                if self.anchor[s] is None:
                    self.anchor[s] = (T_op, self.ik[s].fk(self.command[ARM_SLICES[s]]))
                T_op0, T_w0 = self.anchor[s]
                T = np.eye(4)
                T[:3, 3] = T_w0[:3, 3] + self.profile.motion_scale * (T_op[:3, 3] - T_op0[:3, 3])
                T[:3, :3] = T_op[:3, :3] @ T_op0[:3, :3].T @ T_w0[:3, :3]
                target[ARM_SLICES[s]] = self.ik[s].solve(T, self.command[ARM_SLICES[s]])[0]
        else:
            self.wf.reset()
        glove_in, have = np.full(40, np.nan), []
        for i, s in enumerate(SIDES):
            angles, why = self.gg[s].check(frame.glove[s], frame.glove_valid[s], frame.glove_t_ns[s], now_ns)
            if angles is None:
                holds[s][1] = why
            else:
                glove_in[20 * i : 20 * i + 20] = angles
                have.append((i, s))
        if have:
            angles = self.gf(glove_in, t_s)
            for i, s in have:
                n = self.hands[s].normalize(angles[20 * i : 20 * i + 20])
                target[HAND_SLICES[s]] = self.pinch[s](self.hands[s].joints(n), n)
        else:
            self.gf.reset()
        clipped = target.clip(self.lower, self.upper)
        self.command = self.command + (clipped - self.command).clip(-self.max_step, self.max_step)
        return self.command.copy(), {s: tuple(h) for s, h in holds.items()}


@pytest.fixture(scope="module")
def stream(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kernel")
    profile = calibrator_from_recording(write_calibration_session(tmp / "cal.jsonl"), "synthetic").compute()
    frames = list(frames_from_recording(write_session(tmp / "s.jsonl", seconds=12.0), 30.0))
    rng = np.random.default_rng(3)
    for k, f in enumerate(frames):  # every kind of trouble, now and then
        s = SIDES[k % 2]
        if k % 37 == 5:
            f.wrist_pose[s] = f.wrist_pose[s].copy()
            f.wrist_pose[s][rng.integers(7)] = np.nan
        elif k % 41 == 7:
            f.glove[s] = f.glove[s] + 1.5  # a jump
        elif k % 53 == 11:
            f.wrist_t_ns[s] = f.t_ns - 10**9  # stale
        elif k % 59 == 13:
            f.glove_valid[s] = False
        elif 200 <= k < 215:
            f.engaged = False
        elif k % 61 == 17:
            f.wrist_pose[s] = None
    return profile, frames


def test_kernel_matches_the_components_frame_by_frame(stream):
    profile, frames = stream
    config = RetargetConfig(fps=30)
    rt, ref = Retargeter(profile, config), ReferenceRetargeter(profile, config)
    rt.reset(home_configuration())
    ref.reset(home_configuration())
    kinds, pinches = set(), 0
    for f in frames:
        res = rt.step(f, now_ns=f.t_ns)
        cmd, holds = ref.step(f, now_ns=f.t_ns)
        np.testing.assert_allclose(res.command, cmd, atol=1e-9)
        # the flags a loop reads every tick agree with the per-side diagnostics (built on first read)
        assert res.arm_holding == any(holds[s][0] for s in SIDES)
        assert res.hand_holding == any(holds[s][1] for s in SIDES)
        for s in SIDES:
            assert (res.sides[s].arm_hold, res.sides[s].hand_hold) == holds[s]
            kinds |= {h for h in holds[s] if h}
            pinches += res.sides[s].pinch_finger is not None
            if not holds[s][1]:  # a held hand is not refined this frame
                assert res.sides[s].pinch_finger == ref.pinch[s].last_finger
    assert {"nonfinite", "jump", "stale", "invalid", "disengaged", "missing"} <= kinds
    assert pinches > 20


def test_holds_are_counted_by_reason(stream):
    profile, frames = stream
    rt = Retargeter(profile, RetargetConfig(fps=30))
    rt.reset(home_configuration())
    seen = {"arm": 0, "hand": 0}
    for f in frames:
        res = rt.step(f, now_ns=f.t_ns)
        seen["arm"] += sum(bool(d.arm_hold) for d in res.sides.values())
        seen["hand"] += sum(bool(d.hand_hold) for d in res.sides.values())
    assert rt.counts["arm_holds"] == seen["arm"] > 0 and rt.counts["hand_holds"] == seen["hand"] > 0
    guard_counts = sum(sum(rt.wrist_guard[s].counts.values()) for s in SIDES)
    assert guard_counts == seen["arm"] - sum(f.engaged is False for f in frames) * 2


def test_the_packed_configuration_reads_back_as_the_arrays_it_packs():
    rng = np.random.default_rng(0)
    arrays = {"a": rng.normal(size=(3, 4)), "b": rng.normal(size=(2, 5, 5, 4, 4)), "c": rng.normal(size=7)}
    buf, layout = pack_config(arrays, ("c", "a", "b"), np.float64)
    assert buf.shape == (7 + 12 + 800,) and layout[:, 0].tolist() == [0, 7, 19]
    np.testing.assert_array_equal(_view1(buf, layout, 0), arrays["c"])
    np.testing.assert_array_equal(_view2(buf, layout, 1), arrays["a"])
    np.testing.assert_array_equal(_view5(buf, layout, 2), arrays["b"])
    with pytest.raises(ConfigError, match="'a' is float64; its buffer holds int64"):
        pack_config(arrays, ("a",), np.int64)
    with pytest.raises(ConfigError, match=r"missing: \['d'\]"):
        pack_config(arrays, ("a", "d"), np.float64)
