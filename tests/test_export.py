"""``python -m robots export`` writes files that MuJoCo and Pinocchio load unchanged."""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pinocchio as pin

from robots.layout import JOINT_NAMES


def test_export_cli_writes_loadable_descriptions(tmp_path):
    out = tmp_path / "rig"
    res = subprocess.run(
        [sys.executable, "-m", "robots", "export", "--out", str(out), "--task", "stack_cup"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    model = mujoco.MjModel.from_xml_path(str(out / "rig.xml"))
    assert [model.actuator(i).name for i in range(model.nu)] == list(JOINT_NAMES)
    assert model.body("cup_red").id > 0 and model.ncam == 3
    for side in ("left", "right"):
        arm = pin.buildModelFromUrdf(str(out / f"{side}_ur5_sharpa_wave.urdf"))
        assert arm.nq == 28
        names = [n for n in arm.names if n != "universe"]
        assert set(names) == {n for n in JOINT_NAMES if n.startswith(side)}
        hand = pin.buildModelFromUrdf(str(out / f"{side}_sharpa_wave.urdf"))
        assert hand.nq == 22


def test_exported_mjcf_behaves_like_the_built_scene(tmp_path):
    from robots.export import export_rig
    from robots.sim_rig import SimRig

    export_rig(tmp_path, task=None)
    exported = mujoco.MjModel.from_xml_path(str(tmp_path / "rig.xml"))
    with SimRig(render=False, task=None) as rig:
        built = rig.model
        assert exported.nq == built.nq and exported.nbody == built.nbody
        # MuJoCo writes MJCF numbers with 6 significant digits
        np.testing.assert_allclose(exported.jnt_range, built.jnt_range, rtol=1e-5)
        np.testing.assert_allclose(exported.actuator_gainprm[:, 0], built.actuator_gainprm[:, 0], rtol=1e-5)
        np.testing.assert_allclose(exported.body_mass, built.body_mass, rtol=1e-5, atol=1e-5)
        q = np.random.default_rng(0).uniform(-0.2, 0.2, built.nq) + rig.data.qpos
        d_exp, d_built = mujoco.MjData(exported), mujoco.MjData(built)
        d_exp.qpos[:], d_built.qpos[:] = q, q
        mujoco.mj_kinematics(exported, d_exp)
        mujoco.mj_kinematics(built, d_built)
        np.testing.assert_allclose(d_exp.site_xpos, d_built.site_xpos, atol=2e-5)


def test_export_with_a_bad_hand_model_path_fails_clearly(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "robots", "export", "--out", str(tmp_path), "--hand-model", str(tmp_path / "x")],  # noqa: E501
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 2 and "is not a folder" in res.stderr and "Traceback" not in res.stderr
