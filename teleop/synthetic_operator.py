"""Synthetic operator streams: plausible wrist and glove motion for demos, checks and benchmarks.

Not a model of any real person: smooth multi-sine wrist motion within a comfortable workspace, finger
flexion cycles with periodic thumb-index pinches, sensor noise, at tracker and glove rates. Also a
calibration session (each pose of ``retarget.calibration.POSES`` held, with noise and a few outliers).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from retarget.calibration import POSE_NAMES
from retarget.operator_frame import GLOVE_ANGLE_NAMES, N_GLOVE, SIDES
from robots.rotations import matrix_to_quat, rpy_to_matrix
from teleop.operator_stream import StreamSample, StreamWriter

# Tracking-space wrist positions of a seated operator (m): hands in front, shoulder width apart.
WRIST_HOME = {"left": np.array([0.35, 0.22, 1.05]), "right": np.array([0.35, -0.22, 1.05])}

# Ground-truth ergonomics angles (deg) of the synthetic operator's calibration poses.
_STRETCH = np.array([i for i, n in enumerate(GLOVE_ANGLE_NAMES) if "Spread" not in n])
_SPREAD = np.array([i for i, n in enumerate(GLOVE_ANGLE_NAMES) if "Spread" in n])


def true_pose_angles(pose: str) -> np.ndarray:
    """The synthetic operator's glove angles (deg) for a calibration pose."""
    a = np.zeros(N_GLOVE)
    if pose == "flat":
        a[_STRETCH] = 3.0
        a[_SPREAD] = [2.0, 1.0, 0.0, -1.0, -2.0]
    elif pose == "fist":
        a[_STRETCH] = 80.0
        a[[1, 2, 3]] = [50.0, 45.0, 60.0]  # the thumb flexes less
        a[_SPREAD] = [10.0, 0.0, 0.0, 0.0, 0.0]
    elif pose == "spread":
        a[_STRETCH] = 5.0
        a[_SPREAD] = [40.0, 18.0, 4.0, -14.0, -24.0]
    elif pose.startswith("thumb_"):
        finger = pose.split("_", 1)[1]
        a[_STRETCH] = 10.0
        a[[0, 1, 2, 3]] = [30.0, 40.0, 25.0, 30.0]
        k = ("index", "middle", "ring", "pinky").index(finger)
        base = 4 + 4 * k
        a[base + 1 : base + 4] = [45.0, 50.0, 30.0]
    return a


def write_calibration_session(
    path: str | Path,
    seconds: float = 2.0,
    glove_hz: float = 90.0,
    tracker_hz: float = 120.0,
    R_rig_tracking: np.ndarray | None = None,
    seed: int = 0,
    outlier_fraction: float = 0.03,
) -> Path:
    """A calibration recording with pose markers; ``R_rig_tracking`` is the truth calibration recovers."""
    from retarget.wrist_ik import WristIK
    from robots.layout import ARM_SLICES
    from robots.rig_description import home_configuration

    rng = np.random.default_rng(seed)
    R = np.eye(3) if R_rig_tracking is None else np.asarray(R_rig_tracking)
    home = home_configuration()
    R_tracking_wrist = {}
    for side in SIDES:
        R_rig_wrist = WristIK(side).fk(home[ARM_SLICES[side]])[:3, :3]
        R_tracking_wrist[side] = R.T @ R_rig_wrist  # so that R @ R_tracking_wrist = the robot's home
    t = 0
    with StreamWriter(path, operator="synthetic", note="synthetic calibration session") as w:
        for pose in POSE_NAMES:
            w.write(StreamSample(t, "marker", label=f"pose:{pose}"))
            n_g, n_t = int(seconds * glove_hz), int(seconds * tracker_hz)
            truth = true_pose_angles(pose) if pose != "wrist_neutral" else true_pose_angles("flat")
            for i in range(n_g):
                for side in SIDES:
                    a = truth + rng.normal(0, 0.7, N_GLOVE)
                    if rng.random() < outlier_fraction:
                        a[rng.integers(N_GLOVE)] += rng.choice([-1, 1]) * 60.0  # a glitch
                    w.write(StreamSample(t + int(i * 1e9 / glove_hz), "glove", side, angles_deg=a))
            for i in range(n_t):
                for side in SIDES:
                    noise = rpy_to_matrix(rng.normal(0, 0.01, 3))
                    q = matrix_to_quat(noise @ R_tracking_wrist[side])
                    p = WRIST_HOME[side] + rng.normal(0, 0.002, 3)
                    w.write(StreamSample(t + int(i * 1e9 / tracker_hz), "wrist", side, pose=np.r_[p, q]))
            t += int(seconds * 1e9) + 500_000_000
        w.write(StreamSample(t, "marker", label="end"))
    return Path(path)


def operator_motion(side: str, t: float, amplitude: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(wrist pose (7,) in tracking space, glove angles (20,) deg) at time ``t`` s."""
    sgn = 1.0 if side == "left" else -1.0
    p = WRIST_HOME[side] + amplitude * np.array(
        [0.08 * np.sin(0.7 * t), sgn * 0.05 * np.sin(0.9 * t + 1.0), 0.06 * np.sin(0.5 * t + 0.5)]
    )
    R = rpy_to_matrix(
        amplitude * np.array([0.25 * np.sin(0.6 * t), 0.2 * np.sin(0.8 * t + 0.3), 0.3 * np.sin(0.4 * t)])
    )
    R_down = rpy_to_matrix([np.pi, 0.0, 0.0])
    q = matrix_to_quat(R @ R_down)
    flex = 0.5 - 0.5 * np.cos(0.9 * t)  # 0..1 grasp cycle
    a = (1 - flex) * true_pose_angles("flat") + flex * true_pose_angles("fist")
    pinch = max(0.0, np.sin(0.35 * t)) ** 4  # now and then a thumb-index pinch
    a = (1 - pinch) * a + pinch * true_pose_angles("thumb_index")
    return np.r_[p, q], a


def write_session(
    path: str | Path, seconds: float = 10.0, glove_hz: float = 90.0, tracker_hz: float = 120.0, seed: int = 0
) -> Path:
    """A teleoperation recording: engaged from the start, motion from :func:`operator_motion`, noise."""
    rng = np.random.default_rng(seed)
    events: list[StreamSample] = [StreamSample(0, "clutch", engaged=True)]
    for kind, hz in (("wrist", tracker_hz), ("glove", glove_hz)):
        for i in range(int(seconds * hz)):
            t_ns = int(i * 1e9 / hz)
            for side in SIDES:
                pose, ang = operator_motion(side, t_ns * 1e-9)
                if kind == "wrist":
                    pose = pose.copy()
                    pose[:3] += rng.normal(0, 0.0005, 3)
                    events.append(StreamSample(t_ns, "wrist", side, pose=pose))
                else:
                    events.append(
                        StreamSample(t_ns, "glove", side, angles_deg=ang + rng.normal(0, 0.5, N_GLOVE))
                    )
    events.sort(key=lambda s: s.t_ns)
    with StreamWriter(path, operator="synthetic", note="synthetic teleoperation session") as w:
        for e in events:
            w.write(e)
    return Path(path)
