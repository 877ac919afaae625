"""The retargeter under bad input: wrong shapes, NaN, out-of-order, stale and jumping samples.

Every command must stay within joint limits and the per-step change limit, and resuming after a hold
must never jump.
"""

from __future__ import annotations

import numpy as np
import pytest

from retarget.operator_frame import SIDES, OperatorFrame
from retarget.retargeter import RetargetConfig, Retargeter
from robots.layout import ARM_SLICES, HAND_SLICES, joint_limits
from robots.rig_description import home_configuration

PERIOD_NS = round(1e9 / 30)
T0 = 10**12


@pytest.fixture(scope="module")
def rt():
    return Retargeter(config=RetargetConfig(fps=30))


def frame(k: int, dp=(0.0, 0.0, 0.0), glove_deg: float = 10.0, t_sample: int | None = None) -> OperatorFrame:
    t = T0 + k * PERIOD_NS
    ts = t if t_sample is None else t_sample
    f = OperatorFrame(t_ns=t)
    for s in SIDES:
        y = 0.25 if s == "left" else -0.25
        f.wrist_pose[s] = np.array([0.3 + dp[0], y + dp[1], 1.0 + dp[2], 0.0, 1.0, 0.0, 0.0])
        f.wrist_t_ns[s], f.wrist_valid[s] = ts, True
        f.glove[s] = np.full(20, np.deg2rad(glove_deg))
        f.glove_t_ns[s], f.glove_valid[s] = ts, True
    return f


def run(rt: Retargeter, frames):
    rt.reset(home_configuration())
    return [rt.step(f, now_ns=f.t_ns) for f in frames]


def _assert_safe(rt: Retargeter, results):
    lim = joint_limits()
    prev = home_configuration()
    for r in results:
        assert np.all(r.command >= lim.lower - 1e-12) and np.all(r.command <= lim.upper + 1e-12)
        assert np.all(np.abs(r.command - prev) <= rt.max_step + 1e-9)
        prev = r.command


def test_smooth_motion_moves_without_holds(rt):
    res = run(rt, [frame(k, dp=(0.002 * k, 0, 0), glove_deg=10 + k) for k in range(30)])
    assert not any(r.holding for r in res)
    assert np.abs(res[-1].command - home_configuration()).max() > 0.01
    _assert_safe(rt, res)


def test_wrong_shape_holds_everything_and_is_flagged(rt):
    good = [frame(k) for k in range(5)]
    bad = frame(5)
    bad.glove["right"] = np.zeros(12)
    res = run(rt, [*good, bad])
    assert res[-1].sides["right"].hand_hold.startswith("malformed")
    assert res[-1].sides["left"].arm_hold.startswith("malformed")
    np.testing.assert_array_equal(res[-1].command, res[-2].command)
    assert rt.counts["malformed"] == 1


def test_nan_and_inf_hold_that_part_only(rt):
    frames = [frame(k, dp=(0.003 * k, 0, 0)) for k in range(10)]
    frames[6].wrist_pose["left"] = frames[6].wrist_pose["left"].copy()
    frames[6].wrist_pose["left"][1] = np.nan
    frames[7].glove["right"] = frames[7].glove["right"].copy()
    frames[7].glove["right"][3] = np.inf
    res = run(rt, frames)
    assert res[6].sides["left"].arm_hold == "nonfinite" and not res[6].sides["right"].arm_hold
    np.testing.assert_array_equal(res[6].command[ARM_SLICES["left"]], res[5].command[ARM_SLICES["left"]])
    assert res[7].sides["right"].hand_hold == "nonfinite"
    np.testing.assert_array_equal(res[7].command[HAND_SLICES["right"]], res[6].command[HAND_SLICES["right"]])
    assert np.all(np.isfinite([r.command for r in res]))
    _assert_safe(rt, res)


def test_out_of_order_and_stale_samples_hold(rt):
    frames = [frame(k) for k in range(6)]
    frames.append(frame(6, t_sample=T0 + 5 * PERIOD_NS - 1))  # fresh, but older than the last accepted
    frames.append(frame(7, t_sample=T0 + 7 * PERIOD_NS - int(0.5e9)))  # half a second old: stale
    res = run(rt, frames)
    assert res[6].sides["left"].arm_hold == "out_of_order"
    assert res[6].sides["left"].hand_hold == "out_of_order"
    assert res[7].sides["right"].arm_hold == "stale"


def test_invalid_and_missing_parts_hold(rt):
    frames = [frame(k) for k in range(4)]
    frames[2].wrist_valid["right"] = False
    frames[3].glove["left"] = None
    res = run(rt, frames)
    assert res[2].sides["right"].arm_hold == "invalid"
    assert res[3].sides["left"].hand_hold == "missing"


def test_jump_holds_then_resumes_without_a_jump(rt):
    frames = [frame(k, dp=(0.002 * k, 0, 0)) for k in range(10)]
    frames += [frame(k, dp=(0.5 + 0.002 * k, 0, 0)) for k in range(10, 30)]  # tracker teleports 0.5 m
    res = run(rt, frames)
    assert res[10].sides["left"].arm_hold == "jump"
    # after the jump the mapping re-anchors: the robot continues from where it was, moving only with
    # the operator's *subsequent* motion (0.002 m per frame), never toward the teleported position
    wrist = [rt.ik["left"].fk(r.command[ARM_SLICES["left"]])[:3, 3] for r in res]
    step = np.linalg.norm(np.diff(wrist, axis=0), axis=1)
    assert step[10:].max() < 0.005, step[10:].max()
    _assert_safe(rt, res)


def test_clutch_release_holds_and_reengaging_never_jumps(rt):
    frames = [frame(k, dp=(0.002 * k, 0, 0)) for k in range(40)]
    for f in frames[10:20]:
        f.engaged = False  # operator moves 2 cm while released
    res = run(rt, frames)
    assert all(r.sides["left"].arm_hold == "disengaged" for r in res[10:20])
    wrist = np.array([rt.ik["left"].fk(r.command[ARM_SLICES["left"]])[:3, 3] for r in res])
    np.testing.assert_allclose(wrist[19], wrist[9], atol=1e-9)  # held while released
    # re-engaged: continues from the held pose, not offset by the 2 cm moved while released
    assert np.linalg.norm(wrist[20] - wrist[19]) < 0.004
    assert np.linalg.norm(wrist[39] - wrist[20]) == pytest.approx(0.002 * 19, abs=0.003)


def test_fuzzed_garbage_never_leaves_limits(rt):
    rng = np.random.default_rng(0)
    frames = []
    for k in range(200):
        f = frame(k)
        for s in SIDES:
            choice = rng.integers(6)
            if choice == 0:
                f.wrist_pose[s] = rng.normal(0, 5, 7)
            elif choice == 1:
                f.glove[s] = rng.normal(0, 10, 20)
            elif choice == 2:
                f.wrist_pose[s] = np.full(7, np.nan)
            elif choice == 3:
                f.wrist_t_ns[s] = int(rng.integers(0, T0))
        frames.append(f)
    res = run(rt, frames)
    _assert_safe(rt, res)
    assert np.all(np.isfinite([r.command for r in res]))
