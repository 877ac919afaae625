"""Glove-to-joint mapping, One-Euro filtering and pinch refinement."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.hand_map import HandRetargeter
from retarget.one_euro import OneEuroConfig, OneEuroFilter
from retarget.operator_frame import GLOVE_ANGLE_NAMES
from retarget.pinch import PinchConfig, PinchRefiner
from retarget.profile import CalibrationProfile
from robots.layout import HAND_SLICES, joint_limits
from robots.sharpa_wave import HAND_JOINTS, SIDES, generated_hand

PROFILE = CalibrationProfile.default()


@pytest.mark.parametrize("side", SIDES)
def test_flat_fist_and_limits(side):
    h = HandRetargeter(side, PROFILE.hands[side])
    cal = PROFILE.hands[side]
    lim = joint_limits()
    lo, hi = lim.lower[HAND_SLICES[side]], lim.upper[HAND_SLICES[side]]
    q_flat, _ = h(cal.open)
    q_fist, _ = h(cal.closed)
    flex = [i for i, n in enumerate(HAND_JOINTS) if n.endswith(("MCP_FE", "PIP", "DIP", "IP"))]
    assert np.all(q_fist[flex] > q_flat[flex] + 0.3)  # every flexion joint closes substantially
    assert np.all(q_fist >= lo) and np.all(q_fist <= hi)
    # far beyond the calibrated range: saturates at the calibrated extreme, inside the limits
    beyond = cal.open + 3.0 * (cal.closed - cal.open)
    q, clamped = h(beyond)
    np.testing.assert_array_equal(q, q_fist)
    assert np.all(q >= lo) and np.all(q <= hi) and clamped == 0
    # monotonic in flexion
    mids = [h(cal.open + a * (cal.closed - cal.open))[0] for a in np.linspace(0, 1, 6)]
    assert np.all(np.diff(np.array(mids)[:, flex], axis=0) >= -1e-12)


@pytest.mark.parametrize("side", SIDES)
def test_spread_fans_index_toward_and_pinky_away_from_the_thumb(side):
    h = HandRetargeter(side, PROFILE.hands[side])
    cal = PROFILE.hands[side]
    spread = cal.open.copy()
    idx = [i for i, n in enumerate(GLOVE_ANGLE_NAMES) if "Spread" in n]
    spread[idx] = cal.closed[idx]
    q, _ = h(spread)
    hand = generated_hand(side)
    fk0 = hand.forward_kinematics({})
    fk = hand.forward_kinematics({f"{side}_{n}": float(v) for n, v in zip(HAND_JOINTS, q, strict=True)})
    thumb_dir = np.sign(fk0[f"{side}_thumb_MC"][1, 3])
    dy = {
        f: (fk[f"{side}_{f}_fingertip"][1, 3] - fk0[f"{side}_{f}_fingertip"][1, 3]) * thumb_dir
        for f in ("index", "pinky")
    }
    assert dy["index"] > 0.005 and dy["pinky"] < -0.005, dy


def test_one_euro_smooths_jitter_with_little_lag():
    rng = np.random.default_rng(0)
    f = OneEuroFilter(OneEuroConfig(min_cutoff=1.0, beta=20.0))
    t = np.arange(0, 4, 1 / 120)
    still = np.zeros_like(t)
    noisy = still + rng.normal(0, 0.001, t.size)
    out = np.array([f(np.array([x]), ti)[0] for x, ti in zip(noisy, t, strict=True)])
    assert out[240:].std() < 0.35 * noisy[240:].std()  # jitter at rest is cut by > 3x
    f.reset()
    ramp = 0.3 * t  # 0.3 m/s motion
    out = np.array([f(np.array([x]), ti)[0] for x, ti in zip(ramp, t, strict=True)])
    lag_s = (ramp[-1] - out[-1]) / 0.3
    assert lag_s < 0.05 and f.lag_s == pytest.approx(lag_s, rel=0.5)  # the reported lag is the real one
    # repeated / out-of-order time stamps restart the filter instead of dividing by zero
    assert np.isfinite(f(np.array([1.0]), t[-1])).all() and np.isfinite(f(np.array([1.0]), 0.0)).all()
    assert OneEuroFilter(OneEuroConfig(enabled=False))(np.array([3.0]), 0.0)[0] == 3.0
    with pytest.raises(ValueError, match="min_cutoff"):
        OneEuroConfig(min_cutoff=0)


def _near_pinch(a: float) -> np.ndarray:
    q = np.zeros(22)
    for name, v in (
        ("thumb_CMC_FE", 1.4), ("thumb_MCP_FE", 0.5), ("thumb_IP", 0.4),
        ("index_MCP_FE", 0.9), ("index_PIP", 0.7), ("index_DIP", 0.4),
    ):  # fmt: skip
        q[HAND_JOINTS.index(name)] = a * v
    return q


@pytest.mark.parametrize("side", SIDES)
def test_pinch_refinement_closes_near_pinches(side):
    r = PinchRefiner(side, PinchConfig())
    for a in (0.85, 0.95, 1.0):
        q = _near_pinch(a)
        tips = r.fingertips(q)
        before = np.linalg.norm(tips[1] - tips[0])
        out = r(q)
        tips2 = r.fingertips(out)
        after = np.linalg.norm(tips2[1] - tips2[0])
        assert r.last_finger == "index"
        if before <= r.config.full_distance:
            assert abs(after - r.config.contact_distance) < 0.002, (a, before, after)
        assert abs(after - r.config.contact_distance) < abs(before - r.config.contact_distance)
        lim = joint_limits()
        assert np.all(out >= lim.lower[HAND_SLICES[side]]) and np.all(out <= lim.upper[HAND_SLICES[side]])
    q_open = np.zeros(22)
    np.testing.assert_array_equal(r(q_open), q_open)  # nothing near a pinch: untouched


def test_pinch_intent_from_calibrated_poses_ignores_a_fist():
    hand = HandRetargeter("right", PROFILE.hands["right"])
    cal = PROFILE.hands["right"]
    pinch_pose = cal.open + 0.5 * (cal.closed - cal.open)
    r = PinchRefiner("right", pinch_poses={"index": hand.normalize(pinch_pose)})
    finger, w = r.intent(hand.normalize(pinch_pose))
    assert finger == "index" and w == 1.0
    assert r.intent(hand.normalize(cal.closed)) == (None, 0.0)  # a fist is not this pinch
    assert r.intent(hand.normalize(cal.open)) == (None, 0.0)
    # the weight fades in continuously between the radii
    weights = [
        r.intent(hand.normalize(pinch_pose + a * (cal.closed - pinch_pose)))[1] for a in np.linspace(0, 1, 30)
    ]
    assert np.all(np.diff(weights) <= 1e-12) and max(np.abs(np.diff(weights))) < 0.25
