"""SimRig: tracking, cameras, observations, and what happens to bad commands."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robots.errors import CommandError
from robots.layout import ARMS, DIM, HANDS, JOINT_NAMES, LEFT_ARM, RIGHT_ARM, index_of, joint_limits
from robots.rig_description import RigDescription, home_configuration
from robots.rotations import pose_to_transform
from robots.sharpa_wave import SIDES, fingertip_links
from robots.sim_rig import SimRig, SimRigConfig
from robots.urdf_io import urdf_string


def _run(rig: SimRig, target: np.ndarray, steps: int) -> None:
    for _ in range(steps):
        rig.command(target)
        rig.step()


def _reachable_pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lim = joint_limits()
    q = home_configuration()
    q[ARMS] += rng.uniform(-0.35, 0.35, 12)
    q[HANDS] = rng.uniform(lim.lower[HANDS], lim.upper[HANDS]) * 0.8 + 0.1 * (lim.lower + lim.upper)[HANDS]
    return np.clip(q, lim.lower, lim.upper)


def test_commanded_pose_is_reached(sim_rig):
    sim_rig.reset(1)
    target = _reachable_pose(3)
    _run(sim_rig, target, 90)  # 3 s at 30 fps
    q = sim_rig.observe().q
    err = np.abs(q - target)
    arm_err, hand_err = err[ARMS].max(), err[HANDS].max()
    assert arm_err < 0.01, f"arm tracking error {arm_err:.4f} rad at {JOINT_NAMES[int(err[ARMS].argmax())]}"
    assert hand_err < 0.05, (
        f"hand tracking error {hand_err:.4f} rad at {JOINT_NAMES[12 + int(err[HANDS].argmax())]}"
    )


def test_cameras_are_non_blank_and_sized():
    with SimRig(image_size=(64, 80), task="stack_cup") as rig:
        obs = rig.reset(0)
        assert set(obs.images) == {"head", "left_wrist", "right_wrist"}
        for name, img in obs.images.items():
            assert img.shape == (64, 80, 3) and img.dtype == np.uint8, name
            assert img.std() > 5.0, f"{name} image is flat (std {img.std():.2f})"
            assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20, f"{name} image has too few colours"
            assert obs.image_t_ns[name] >= obs.t_ns


def test_wrist_camera_view_follows_its_arm(sim_rig):
    sim_rig.reset(0)
    before = sim_rig.observe()
    target = sim_rig.target
    target[index_of("left_shoulder_pan")] += 0.6
    target[index_of("left_wrist_1")] -= 0.4
    _run(sim_rig, target, 45)
    after = sim_rig.observe()

    def change(cam):
        return np.abs(after.images[cam].astype(float) - before.images[cam].astype(float)).mean()

    assert change("left_wrist") > 10.0, f"left wrist view barely changed ({change('left_wrist'):.2f})"
    assert change("left_wrist") > 3 * change("right_wrist")


def test_observation_contents(sim_rig):
    obs = sim_rig.reset(2)
    assert obs.q.shape == (DIM,) and obs.qd.shape == (DIM,)
    np.testing.assert_allclose(obs.q, home_configuration(), atol=1e-9)
    for side in SIDES:
        pose = obs.pose_base_wrist[side]
        assert pose.shape == (7,) and abs(np.linalg.norm(pose[3:]) - 1) < 1e-9
        assert obs.p_wrist_fingertips[side].shape == (5, 3)
    assert obs.sim_time == 0.0 and isinstance(obs.t_ns, int)


def test_wrist_and_fingertips_match_pinocchio_fk(sim_rig):
    """MuJoCo's wrist pose and fingertips equal Pinocchio FK of the exported arm+hand URDF."""
    sim_rig.reset(0)
    q = _reachable_pose(11)
    sim_rig.set_joint_positions(q)
    obs = sim_rig.observe()
    desc = RigDescription()
    for side, arm in (("left", LEFT_ARM), ("right", RIGHT_ARM)):
        model = pin.buildModelFromXML(urdf_string(desc.arm_hand_tree(side)))
        data = model.createData()
        qp = pin.neutral(model)
        for i, name in enumerate(JOINT_NAMES):
            if name.startswith(side) and model.existJointName(name):
                qp[model.idx_qs[model.getJointId(name)]] = q[i]
        pin.framesForwardKinematics(model, data, qp)
        T_armbase_wrist = data.oMf[model.getFrameId(f"{side}_hand_flange")].homogeneous
        T_base_wrist = desc.T_base_armbase(side) @ T_armbase_wrist
        np.testing.assert_allclose(pose_to_transform(obs.pose_base_wrist[side]), T_base_wrist, atol=1e-6)
        wrist = data.oMf[model.getFrameId(f"{side}_hand_flange")]
        tips = np.stack(
            [(wrist.inverse() * data.oMf[model.getFrameId(f)]).translation for f in fingertip_links(side)]
        )
        np.testing.assert_allclose(obs.p_wrist_fingertips[side], tips, atol=1e-6)
        assert arm.stop - arm.start == 6


def test_bad_commands_are_rejected_and_the_rig_holds(sim_rig):
    sim_rig.reset(0)
    held = sim_rig.target
    with pytest.raises(CommandError, match=r"shape \(56,\)"):
        sim_rig.command(np.zeros(12))
    bad = held.copy()
    bad[index_of("right_index_PIP")] = np.nan
    with pytest.raises(CommandError, match="right_index_PIP"):
        sim_rig.command(bad)
    np.testing.assert_array_equal(sim_rig.target, held)
    assert sim_rig.filter.counts["rejected"] == 2


def test_out_of_range_is_clamped_and_reported(sim_rig):
    sim_rig.reset(0)
    lim = joint_limits()
    req = sim_rig.target
    i = index_of("right_thumb_CMC_AA")
    req[i] = lim.upper[i] + 1.0
    report = sim_rig.command(req)
    assert report.clamped[i] and report.n_clamped == 1
    # the hand joint may move at most its rated velocity per period toward the clamped bound
    assert report.target[i] <= lim.upper[i]
    _run(sim_rig, req, 30)
    assert sim_rig.target[i] == pytest.approx(lim.upper[i])
    assert lim.lower[i] - 1e-3 <= sim_rig.observe().q[i] <= lim.upper[i] + 1e-2


def test_large_steps_are_rate_limited(sim_rig):
    sim_rig.reset(0)
    req = sim_rig.target
    i = index_of("left_shoulder_pan")
    req[i] += 1.0  # far more than 3.15 rad/s * (1/30) s
    report = sim_rig.command(req)
    assert report.rate_limited[i] and report.n_rate_limited == 1
    assert report.target[i] - home_configuration()[i] == pytest.approx(joint_limits().velocity[i] / 30.0)
    np.testing.assert_array_equal(np.delete(report.target, i), np.delete(home_configuration(), i))


def test_many_commands_within_one_period_move_at_most_one_periods_worth(sim_rig):
    """Sample-driven retargeting commands several times per step: together they stay within the limit."""
    sim_rig.reset(0)
    i = index_of("left_shoulder_pan")
    vmax_step = joint_limits().velocity[i] / 30.0
    for k in range(1, 6):  # each one asks for a bit more than the last
        req = sim_rig.target
        req[i] = home_configuration()[i] + 0.5 * k * vmax_step
        sim_rig.command(req)
    assert sim_rig.target[i] - home_configuration()[i] == pytest.approx(vmax_step)
    sim_rig.step()  # the next period starts from there
    req = sim_rig.target
    req[i] += 1.0
    assert sim_rig.command(req).target[i] - home_configuration()[i] == pytest.approx(2 * vmax_step)


def test_reset_is_seeded(sim_rig):
    def cups(seed):
        sim_rig.reset(seed)
        return sim_rig.data.xpos[sim_rig.model.body("cup_red").id].copy()

    np.testing.assert_array_equal(cups(5), cups(5))
    assert np.linalg.norm(cups(5) - cups(6)) > 1e-3


def test_physics_step_divides_the_control_period():
    rig = SimRig(SimRigConfig(fps=30.0, render=False, task=None))
    assert rig.n_substeps * rig.physics_dt == pytest.approx(1 / 30)
    assert rig.physics_dt <= 0.002
    rig.command(rig.target)
    rig.step()
    assert rig.data.time == pytest.approx(1 / 30)
    rig.close()
    with pytest.raises(RuntimeError, match="closed"):
        rig.step()


def test_config_validation_names_the_bad_value():
    with pytest.raises(ValueError, match="fps"):
        SimRigConfig(fps=0)
    with pytest.raises(ValueError, match="image_size"):
        SimRigConfig(image_size=(8, 8))
    with pytest.raises(ValueError, match="unknown cameras"):
        SimRig(cameras=("belly",), render=False)


def test_official_hand_model_builds_the_same_rig(sharpa_dir):
    """With the vendor's model (meshes), the rig compiles and fingertips agree with the generated one."""
    q = _reachable_pose(5)
    tips = {}
    for label, desc in (
        ("generated", RigDescription()),
        ("official", RigDescription(hand_model_dir=sharpa_dir)),
    ):
        with SimRig(description=desc, render=False, task=None) as rig:
            rig.set_joint_positions(q)
            tips[label] = rig.observe().p_wrist_fingertips
    for side in SIDES:
        np.testing.assert_allclose(tips["official"][side], tips["generated"][side], atol=1e-3)
