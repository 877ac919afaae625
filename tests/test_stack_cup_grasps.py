"""The Stack Cup grasp timeline read from trial logs: a hand-made trial with known grasp and release."""

import numpy as np
import pytest

from robots.layout import RIGHT_HAND
from workflows.stack_cup_grasps import catch_step, format_table, grasp_of, summary, trial_grasps


def _trial(n=90, lift_at=30, open_at=60):
    """A 3 s trial at 30 fps: hand closes at step 20, cup up 10 cm from step 30, hand opens at 60."""
    t = np.arange(n) / 30.0
    action = np.zeros((n, 56))
    action[20:open_at, RIGHT_HAND] = 0.6  # 22 joints x 0.6 = 13.2 rad summed: closed
    red = np.tile([0.40, -0.25, 0.0], (n, 1))
    red[lift_at:, 2] = 0.10
    red[lift_at:, 0] = np.linspace(0.40, 0.54, n - lift_at)  # carried towards the blue cup
    blue = np.tile([0.55, -0.25, 0.0], (n, 1))
    return t, action, red, blue, red[:, 2] >= 0.02


def test_grasp_times_heights_and_offsets():
    t, action, red, blue, lifted = _trial()
    g = grasp_of("trial_000", t, action, red, blue, lifted, open_below=6.0)
    assert g.t_grasp == pytest.approx(1.0)
    assert g.t_open == pytest.approx(2.0)
    assert g.height_grasp_cm == pytest.approx(10.0)
    assert g.offset_grasp_cm == pytest.approx(15.0)
    assert g.height_open_cm == pytest.approx(10.0)
    assert 1.0 < g.closest_cm < g.offset_open_cm < g.offset_grasp_cm
    assert g.wrist_cup_cm is None
    assert "trial_000" in format_table([g])
    assert summary([g]).startswith("1 grasped")
    assert f"closest offset median {g.closest_cm:.1f} cm, 1 within 1.5 cm" in summary([g])  # 1.0 cm


def test_the_arrival_clearance_is_the_cups_bottom_above_the_blue_rim_where_the_axes_first_meet():
    t, action, red, blue, lifted = _trial()  # carried at 10 cm to 1 cm of the blue cup's axis
    g = grasp_of("trial_000", t, action, red, blue, lifted, open_below=6.0)
    assert g.arrive_clearance_cm == pytest.approx(10.0 - 8.5)  # the blue cup's rim is 8.5 cm up
    assert "came within 2 cm of the blue cup's axis in 1, at a median of 1.5 cm above its rim" in summary([g])
    assert "| 1.5 |" in format_table([g])
    far = grasp_of("trial_001", t, action, red, blue + [0.1, 0.0, 0.0], lifted, open_below=6.0)
    assert far.arrive_clearance_cm is None  # never over the blue cup


def test_wrist_offsets_at_the_grasp_and_their_spread():
    t, action, red, blue, lifted = _trial()
    grasps = []
    for dy in (0.0, 0.02):  # two grasps, the second 2 cm further along y on the cup
        wrist = red + [-0.06, 0.11 + dy, 0.07]
        grasps.append(grasp_of("t", t, action, red, blue, lifted, 6.0, wrist))
    np.testing.assert_allclose(grasps[0].wrist_cup_cm, [-6.0, 11.0, 7.0])
    np.testing.assert_allclose(grasps[1].wrist_cup_cm, [-6.0, 13.0, 7.0])
    assert "y 1.00" in summary(grasps) and "x 0.00" in summary(grasps)  # std of (11, 13) is 1
    assert "-6.0, 13.0, 7.0" in format_table(grasps)


def test_no_grasp_and_hand_kept_closed():
    t, action, red, blue, lifted = _trial()
    assert grasp_of("x", t, action, red, blue, np.zeros_like(lifted), 6.0) is None
    action[:, RIGHT_HAND] = 0.6
    g = grasp_of("x", t, action, red, blue, lifted, 6.0)
    assert g.t_open is None and g.offset_open_cm is None


def test_reads_eval_trial_logs(tmp_path):
    t, action, red, blue, lifted = _trial()
    unit = np.tile([1.0, 0, 0, 0], (len(t), 1))  # upright
    objects = np.concatenate([red, unit, blue, unit], axis=1)  # (N, 14): red pose, blue pose
    (tmp_path / "trials").mkdir()
    np.savez(
        tmp_path / "trials" / "trial_000.npz",
        t=t,
        state=action,
        action=action,
        stages=np.stack([lifted, np.zeros_like(lifted)], axis=1),
        objects=objects,
        stage_names=np.array(["grasp_cup", "stack_cup"]),
        object_names=np.array(["cup_red", "cup_blue"]),
    )
    n, grasps = trial_grasps(tmp_path, 6.0)
    assert n == 1 and grasps[0].t_open == pytest.approx(2.0)
    with pytest.raises(FileNotFoundError, match="no trial logs"):
        trial_grasps(tmp_path / "missing", 6.0)


def test_target_fit_tells_a_policy_that_follows_the_blue_cup_from_one_that_ignores_it():
    from workflows.stack_cup_grasps import Grasp, target_fit

    fit = "placed cup vs the blue cup, slope x 1.00 (red start 0.00), y 1.00 (red start 0.00)"
    rng = np.random.default_rng(0)

    def grasps(follow: bool) -> list[Grasp]:
        out = []
        for i in range(12):
            blue, start = rng.normal(0, 0.03, 2), rng.normal(0, 0.03, 2)
            placed = blue if follow else start + 0.2  # the demonstrator's, or the mean-seeking policy's
            xy = {"placed_xy": tuple(placed), "blue_xy": tuple(blue), "start_xy": tuple(start)}
            out.append(Grasp(f"t{i}", 1.0, 2.0, 5.0, 10.0, 1.0, 1.0, 10.0, 1.0, **xy))
        return out

    assert target_fit(grasps(True)).replace("-0.00", "0.00") == fit
    assert "x 0.00 (red start 1.00)" in target_fit(grasps(False)).replace("-0.00", "0.00")
    assert target_fit(grasps(True)[:3]) == ""  # too few trials to fit


def test_the_carry_height_tells_a_lift_then_carry_from_a_cut_corner():
    """Lifted to 12 cm then carried: 3 cm sideways at 12 cm. Carried while still lifting: lower there,
    and counted below the blue cup's rim."""
    n = 90
    t, action, _, blue, _ = _trial(n)
    high = np.tile([0.40, -0.25, 0.0], (n, 1))
    high[30:, 2] = np.minimum(0.12, np.arange(n - 30) * 0.01)  # up 1 cm a step to 12 cm
    high[42:, 0] = 0.40 + np.arange(n - 42) * 0.005  # then sideways, 0.5 cm a step
    cut = np.tile([0.40, -0.25, 0.0], (n, 1))
    cut[30:, 2] = np.arange(n - 30) * 0.002  # 0.2 cm a step up ...
    cut[30:, 0] = 0.40 + np.arange(n - 30) * 0.005  # ... while moving 0.5 cm a step sideways
    g_high = grasp_of("high", t, action, high, blue, high[:, 2] >= 0.005, 6.0)
    g_cut = grasp_of("cut", t, action, cut, blue, cut[:, 2] >= 0.001, 6.0)
    assert g_high.carry_height_cm == pytest.approx(12.0)
    assert g_cut.carry_height_cm < 2.0  # sideways 3 cm after about 6 steps, 1.2 cm up
    text = summary([g_high, g_cut])
    assert "carried 3 cm sideways in 2" in text and "1 below the blue cup's rim (8.5 cm)" in text


CUP_H = 0.085  # cup height


def _lowered_trial(offset_m: float, lowest_above_rim: float) -> tuple[np.ndarray, np.ndarray]:
    """A red cup lifted over the rim, brought over the blue one, lowered to ``lowest_above_rim`` below
    it and lifted back out, at 30 steps a second."""
    z = np.concatenate([
        np.zeros(10),
        np.linspace(0.0, CUP_H + 0.04, 20),  # lifted
        np.full(20, CUP_H + 0.04),  # carried over
        np.linspace(CUP_H + 0.04, CUP_H + lowest_above_rim, 20),  # lowered in
        np.linspace(CUP_H + lowest_above_rim, CUP_H + 0.02, 20),  # pulled back up
    ])  # fmt: skip
    x = np.concatenate([np.full(30, 0.2), np.linspace(0.2, offset_m, 20), np.full(40, offset_m)])
    red = np.stack([x, np.zeros_like(x), z], axis=1)
    return red, np.zeros_like(red)


def test_the_catch_is_the_deepest_point_after_sinking_in_near_the_axis():
    red, blue = _lowered_trial(0.006, -0.015)
    k = catch_step(red, blue, CUP_H, near_cm=1.5, fps=30.0)
    assert k == 69  # the bottom of the lowering
    assert abs(red[k, 2] - CUP_H + 0.015) < 1e-12


def test_no_catch_off_the_axis_or_without_a_lift():
    red, blue = _lowered_trial(0.03, -0.015)  # lowered 3 cm off the axis: beside the cup, not in it
    assert catch_step(red, blue, CUP_H, near_cm=1.5, fps=30.0) is None
    flat = np.zeros((50, 3))
    assert catch_step(flat, flat.copy(), CUP_H, near_cm=1.5, fps=30.0) is None  # never lifted
