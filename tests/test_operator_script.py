"""teleop.experts.operator_script: the clutch inverse, glove shapes, waypoint timing, disturbances."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.hand_map import HandRetargeter
from retarget.one_euro import OneEuroConfig
from retarget.operator_frame import OperatorFrame
from retarget.profile import CalibrationProfile
from retarget.retargeter import RetargetConfig, Retargeter
from robots.layout import ARM_SLICES
from robots.rig_description import home_configuration
from robots.rotations import matrix_to_quat, rpy_to_matrix
from teleop.experts import Disturbances, make_expert
from teleop.experts.operator_script import ClutchMap, GloveMap, SideScript, min_jerk


def _frame(t_ns: int, poses: dict, gloves: dict) -> OperatorFrame:
    return OperatorFrame(
        t_ns=t_ns,
        wrist_pose=poses,
        wrist_valid=dict.fromkeys(poses, True),
        wrist_t_ns=dict.fromkeys(poses, t_ns),
        glove=gloves,
        glove_valid=dict.fromkeys(gloves, True),
        glove_t_ns=dict.fromkeys(gloves, t_ns),
    )


def test_clutch_map_inverts_the_retargeters_clutch_with_alignment_and_scale():
    profile = CalibrationProfile.default("t")
    profile.R_rig_tracking = rpy_to_matrix([0.1, -0.2, 0.7])
    profile.motion_scale = 1.5
    rt = Retargeter(profile, RetargetConfig(wrist_filter=OneEuroConfig(enabled=False)))
    home = home_configuration()
    rt.reset(home)
    W0 = {s: rt.ik[s].fk(home[ARM_SLICES[s]]) for s in ("left", "right")}
    tracker0 = {}
    for s, p in (("left", [0.3, 0.2, 1.0]), ("right", [0.3, -0.2, 1.0])):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rpy_to_matrix([0.3, 0.1, -0.4]), p
        tracker0[s] = T
    clutch = ClutchMap(profile, W0, tracker0)
    gloves = {s: np.zeros(20) for s in ("left", "right")}
    pose0 = {s: np.r_[T[:3, 3], matrix_to_quat(T[:3, :3])] for s, T in tracker0.items()}
    res = rt.step(_frame(1_000_000, pose0, gloves), now_ns=1_000_000)
    seen = {s: d.T_base_target for s, d in res.sides.items()}  # the wrist targets the IK was given
    for s in ("left", "right"):  # at engagement the target is where the wrist already is
        np.testing.assert_allclose(seen[s], W0[s], atol=1e-9)
    wanted = {}
    for s in ("left", "right"):
        T = W0[s].copy()
        T[:3, 3] += [0.04, -0.03, 0.05]
        T[:3, :3] = rpy_to_matrix([0.2, -0.1, 0.3]) @ T[:3, :3]
        wanted[s] = T
    poses = {s: clutch.tracker_pose(s, wanted[s]) for s in ("left", "right")}
    res = rt.step(_frame(34_000_000, poses, gloves), now_ns=34_000_000)
    for s in ("left", "right"):
        np.testing.assert_allclose(res.sides[s].T_base_target, wanted[s], atol=1e-9)


def test_glove_map_round_trips_through_the_retargeters_normalization():
    profile = CalibrationProfile.default("t")
    gm = GloveMap(profile, "right")
    hand = HandRetargeter("right", profile.hands["right"])
    rng = np.random.default_rng(0)
    shape = rng.uniform(0.05, 0.95, 20)
    np.testing.assert_allclose(hand.normalize(np.deg2rad(gm.degrees(shape))), shape, atol=1e-12)
    q = hand.joints(shape)  # within limits by construction
    recovered = gm.shape_for_joints(q)
    np.testing.assert_allclose(hand.joints(recovered), q, atol=1e-9)
    assert gm.degrees(np.full(20, 5.0)).max() <= np.rad2deg(profile.hands["right"].closed).max() + 1e-9


def test_side_script_reaches_each_waypoint_smoothly():
    T0 = np.eye(4)
    T1 = np.eye(4)
    T1[:3, 3] = [0.1, 0.0, 0.2]
    T1[:3, :3] = rpy_to_matrix([0.0, 0.0, np.pi / 2])
    sc = SideScript(T0, np.zeros(20))
    sc.add(2.0, T1, np.ones(20))
    sc.add(1.0)  # hold
    assert sc.end_time == pytest.approx(3.0)
    T, h = sc.sample(2.0)
    np.testing.assert_allclose(T, T1, atol=1e-12)
    np.testing.assert_allclose(h, 1.0)
    T_mid, h_mid = sc.sample(1.0)
    np.testing.assert_allclose(T_mid[:3, 3], [0.05, 0.0, 0.1], atol=1e-12)  # min-jerk is symmetric
    np.testing.assert_allclose(h_mid, 0.5)
    eps = 1e-4  # zero velocity at both ends of a segment
    assert min_jerk(eps) / eps < 1e-6 and (1 - min_jerk(1 - eps)) / eps < 1e-6
    np.testing.assert_allclose(sc.sample(2.5)[0], T1, atol=1e-12)
    sc.restart_at(5.0)
    assert sc.end_time == 5.0 and np.allclose(sc.sample(4.0)[0], T1)
    with pytest.raises(ValueError, match="duration"):
        sc.add(0.0)


def test_disturbances_validate_their_ranges():
    with pytest.raises(ValueError, match="tremor_m"):
        Disturbances(tremor_m=0.5)
    with pytest.raises(ValueError, match="regrasp_prob"):
        Disturbances(regrasp_prob=1.5)
    with pytest.raises(ValueError, match="aim_m"):
        Disturbances(aim_m=0.05)
    with pytest.raises(ValueError, match="pace"):
        Disturbances(pace=-0.1)
    with pytest.raises(ValueError, match="loose_lower_prob"):
        Disturbances(loose_lower_prob=2.0)
    with pytest.raises(ValueError, match="loose_lower_m"):
        Disturbances(loose_lower_m=0.05)
    with pytest.raises(ValueError, match=r"unknown disturbances 'shaky'.*human-loose"):
        Disturbances.named("shaky")
    assert Disturbances.named("none") is None and Disturbances.named("human") == Disturbances.human()
    loose = Disturbances.named("human-loose")
    assert loose.loose_lower_prob > 0 and loose.loose_lower_m > 0
    assert Disturbances.human().loose_lower_prob == 0  # the human preset records as before
    d = Disturbances.human()
    assert 0 < d.tremor_m < 0.002 and d.delay_s > 0 and 0 < d.aim_m <= 0.02 and 0 < d.pace < 0.5


def test_a_script_at_another_pace_stretches_every_duration():
    T0 = np.eye(4)
    T1 = np.eye(4)
    T1[:3, 3] = [0.1, 0.0, 0.0]
    slow = SideScript(T0, np.zeros(20), time_scale=1.5)
    slow.add(2.0, T1)
    slow.add(1.0)
    assert slow.end_time == pytest.approx(4.5)
    np.testing.assert_allclose(slow.sample(1.5)[0][:3, 3], [0.05, 0.0, 0.0], atol=1e-12)  # mid-segment
    with pytest.raises(ValueError, match="time_scale"):
        SideScript(T0, np.zeros(20), time_scale=0.0)


def test_aim_errors_are_horizontal_and_a_steady_operator_draws_none(sim_rig):
    steady = make_expert("stack_cup", sim_rig, seed=3)
    before = steady.rng.bit_generator.state
    np.testing.assert_array_equal(steady.aim_error(), np.zeros(3))
    assert steady.rng.bit_generator.state == before  # steady seeds plan exactly as without the option
    shaky = make_expert("stack_cup", sim_rig, disturbances=Disturbances(aim_m=0.01), seed=3)
    errs = np.array([shaky.aim_error() for _ in range(400)])
    assert np.all(errs[:, 2] == 0.0)
    assert 0.008 < errs[:, :2].std() < 0.012  # the configured spread, per horizontal axis


def test_loose_lowering_offsets_are_horizontal_in_range_and_a_steady_operator_draws_none(sim_rig):
    steady = make_expert("stack_cup", sim_rig, seed=3)
    before = steady.rng.bit_generator.state
    assert steady.loose_offset() is None
    assert steady.rng.bit_generator.state == before
    loose = make_expert(
        "stack_cup", sim_rig, disturbances=Disturbances(loose_lower_prob=0.5, loose_lower_m=0.009), seed=3
    )
    draws = [loose.loose_offset() for _ in range(400)]
    offs = np.array([d for d in draws if d is not None])
    assert 150 < len(offs) < 250  # about half
    r = np.hypot(offs[:, 0], offs[:, 1])
    assert np.all(offs[:, 2] == 0.0) and r.min() >= 0.003 and r.max() <= 0.009


def test_an_operators_pace_is_drawn_once_per_episode_within_its_range(sim_rig):
    scales = []
    for seed in range(12):
        expert = make_expert("stack_cup", sim_rig, disturbances=Disturbances(pace=0.2), seed=seed)
        expert.start()
        left, right = expert.script["left"].time_scale, expert.script["right"].time_scale
        assert left == right  # one operator, one pace for both hands
        scales.append(left)
    assert min(scales) >= 0.8 and max(scales) <= 1.2 and np.std(scales) > 0.03
    expert = make_expert("stack_cup", sim_rig, seed=0)
    expert.start()
    assert expert.script["right"].time_scale == 1.0


def test_an_expert_refuses_a_rig_running_another_task(sim_rig):
    from robots.sim_rig import SimRig

    with SimRig(task=None, render=False) as empty:
        with pytest.raises(ValueError, match="stack_cup"):
            make_expert("stack_cup", empty)
    with pytest.raises(ValueError, match="no scripted expert"):
        make_expert("fold_laundry", sim_rig)
