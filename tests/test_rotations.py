from __future__ import annotations

import numpy as np

from robots import rotations as rot


def test_round_trips():
    rng = np.random.default_rng(0)
    for _ in range(100):
        rpy = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi])
        R = rot.rpy_to_matrix(rpy)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(rot.rpy_to_matrix(rot.matrix_to_rpy(R)), R, atol=1e-9)
        q = rot.matrix_to_quat(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(rot.quat_to_matrix(q), R, atol=1e-9)
        np.testing.assert_allclose(rot.quat_xyzw_to_wxyz(rot.quat_wxyz_to_xyzw(q)), q)
    T = rot.make_transform(rot.rpy_to_matrix([0.1, 0.2, 0.3]), [1, 2, 3])
    np.testing.assert_allclose(rot.pose_to_transform(rot.transform_to_pose(T)), T, atol=1e-12)


def test_quaternion_order_is_wxyz():
    # 90 degrees about z
    q = rot.matrix_to_quat(rot.rpy_to_matrix([0, 0, np.pi / 2]))
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
