"""Wrist IK, both solvers (compiled DLS, PlaCo): reachable targets are reached; unreachable and
singular ones never make a jump; on the same target stream the two agree."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.wrist_ik import WristIK, WristIKConfig
from robots.layout import ARM_SLICES, joint_limits
from robots.rig_description import home_configuration
from robots.rotations import rpy_to_matrix


@pytest.fixture(scope="module", params=[(s, k) for s in ("left", "right") for k in ("dls", "placo")], ids=str)
def ik(request):
    side, solver = request.param
    return WristIK(side, config=WristIKConfig(dt=1 / 30, solver=solver))


def test_reachable_target_is_reached(ik):
    q = home_configuration()[ARM_SLICES[ik.side]]
    T = ik.fk(q)
    T_target = T.copy()
    T_target[:3, 3] += [0.06, -0.05, -0.08]
    T_target[:3, :3] = rpy_to_matrix([0.2, -0.1, 0.3]) @ T[:3, :3]
    for _ in range(30):
        q, pos_err, rot_err = ik.solve(T_target, q)
    assert pos_err < 1e-3 and rot_err < 1e-2
    np.testing.assert_allclose(ik.fk(q), T_target, atol=2e-3)


def test_unreachable_target_gives_bounded_motion(ik):
    lim = joint_limits()
    vmax = lim.velocity[ARM_SLICES[ik.side]] / 30
    q = home_configuration()[ARM_SLICES[ik.side]]
    T_far = ik.fk(q)
    T_far[:3, 3] += [2.0, 0.0, 1.0]  # 2 m away: outside the UR5's reach
    errs = []
    for _ in range(60):
        q_new, pos_err, _ = ik.solve(T_far, q)
        assert np.all(np.isfinite(q_new))
        assert np.all(np.abs(q_new - q) <= vmax + 1e-6), "joint speed limit exceeded"
        assert np.all(q_new >= lim.lower[ARM_SLICES[ik.side]]) and np.all(
            q_new <= lim.upper[ARM_SLICES[ik.side]]
        )
        q = q_new
        errs.append(pos_err)
    assert errs[-1] < errs[0]  # it reaches toward the target as far as it can
    assert errs[-1] > 0.5  # and honestly reports that it cannot get there


def test_through_the_wrist_singularity_stays_bounded(ik):
    q = home_configuration()[ARM_SLICES[ik.side]].copy()
    q[4] = 0.0  # wrist_2 = 0: wrist singularity (wrist_1 and wrist_3 aligned)
    T = ik.fk(q)
    T[:3, :3] = rpy_to_matrix([0.0, 0.0, 0.4]) @ T[:3, :3]
    vmax = joint_limits().velocity[ARM_SLICES[ik.side]] / 30
    for _ in range(30):
        q_new, _, _ = ik.solve(T, q)
        assert np.all(np.abs(q_new - q) <= vmax + 1e-6)
        q = q_new


def test_compiled_dls_and_placo_agree_on_a_target_stream():
    solvers = {k: WristIK("right", config=WristIKConfig(dt=1 / 30, solver=k)) for k in ("dls", "placo")}
    q0 = home_configuration()[ARM_SLICES["right"]]
    T0 = solvers["dls"].fk(q0)
    q = dict.fromkeys(solvers, q0)
    for k in range(90):  # a 3 s sweep: 12 cm circle and a wrist roll
        a = 2 * np.pi * k / 90
        T = T0.copy()
        T[:3, 3] += 0.06 * np.array([np.cos(a) - 1, np.sin(a), 0.5 * np.sin(2 * a)])
        T[:3, :3] = rpy_to_matrix([0.3 * np.sin(a), 0.0, 0.2 * np.sin(a)]) @ T0[:3, :3]
        err = {}
        for name, ik in solvers.items():
            q[name], err[name], _ = ik.solve(T, q[name])
        assert err["dls"] < 1e-3 and err["placo"] < 2e-3, err
        wrist = {name: solvers["dls"].fk(q[name])[:3, 3] for name in solvers}
        assert np.linalg.norm(wrist["dls"] - wrist["placo"]) < 2e-3


def test_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="solver"):
        WristIKConfig(solver="ikfast")
