"""The operator beside the robot: the wrist trackers' frames and a schematic hand per glove.

Tracker poses live in the tracking space; they are turned into the rig frame with the calibration's
``R_rig_tracking`` and shifted as a pair to an anchor behind the rig, so the operator's motion is seen
next to the retargeted robot hands without overlapping them. The glove hand is a stick figure posed
from the 20 Manus angles (spread and three flexions per finger) in the wrist frame convention of the
rig (palm towards +x, fingers along +z): it shows what the glove reports, not a calibrated hand model.
"""

from __future__ import annotations

import numpy as np
import viser

from retarget.operator_frame import N_GLOVE, SIDES, OperatorFrame
from robots.errors import ConfigError
from robots.rotations import matrix_to_quat, quat_to_matrix

ROOT = "/operator"
ANCHOR = np.array([-0.75, 0.0, 0.35])  # where the midpoint of the operator's wrists is drawn, m
_SEGMENTS = (0.045, 0.028, 0.022)  # proximal, middle, distal phalanx lengths, m
_BASES = {"index": 0.025, "middle": 0.008, "ring": -0.01, "pinky": -0.027}  # lateral offsets (right hand)
_COLORS = {"left": (40, 120, 255), "right": (255, 90, 40)}


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def glove_skeleton(side: str, angles: np.ndarray) -> np.ndarray:
    """(N, 2, 3) line segments of a hand posed from 20 glove angles, in the wrist frame."""
    a = np.asarray(angles, dtype=float)
    if a.shape != (N_GLOVE,):
        raise ConfigError(f"glove angles must have shape ({N_GLOVE},), got {a.shape}")
    mirror = 1.0 if side == "right" else -1.0
    segs = []
    # thumb: spread about the palm normal (x), then three flexions bending towards the palm
    base = np.array([0.015, 0.03 * mirror, 0.025])
    R = _rot("x", -mirror * (0.6 + a[0]))
    p = base
    segs.append((np.zeros(3), base))
    for i, length in enumerate(_SEGMENTS):
        R = R @ _rot("y", a[1 + i] * 0.8)
        q = p + R @ np.array([0.0, 0.0, length])
        segs.append((p, q))
        p = q
    for f, lateral in enumerate(_BASES.values()):
        k = 4 + 4 * f
        base = np.array([0.0, lateral * mirror, 0.085])
        segs.append((np.zeros(3), base))
        R = _rot("x", -mirror * a[k])
        p = base
        for i, length in enumerate(_SEGMENTS):
            R = R @ _rot("y", a[k + 1 + i])
            q = p + R @ np.array([0.0, 0.0, length])
            segs.append((p, q))
            p = q
    return np.array(segs, dtype=np.float32)


class OperatorView:
    """Tracker frames and glove hands, updated from :class:`OperatorFrame` values."""

    def __init__(self, server: viser.ViserServer, R_rig_tracking: np.ndarray | None = None):
        self.server = server
        self.R = np.eye(3) if R_rig_tracking is None else np.asarray(R_rig_tracking, dtype=float)
        self._center: np.ndarray | None = None  # tracking-space midpoint fixed at the first valid frame
        self.frames = {
            s: server.scene.add_frame(
                f"{ROOT}/{s}_tracker", axes_length=0.08, axes_radius=0.004, visible=False
            )
            for s in SIDES
        }
        self.hands = {
            s: server.scene.add_line_segments(
                f"{ROOT}/{s}_tracker/glove",
                glove_skeleton(s, np.zeros(N_GLOVE)),
                _COLORS[s],
                thickness=0.006,
                visible=False,
            )
            for s in SIDES
        }
        server.scene.add_label(f"{ROOT}/label", "operator", position=ANCHOR + np.array([0, 0, 0.25]))

    def show(self, frame: OperatorFrame) -> None:
        valid = {s: frame.wrist_valid.get(s) and frame.wrist_pose.get(s) is not None for s in SIDES}
        pts = [self.R @ np.asarray(frame.wrist_pose[s][:3]) for s in SIDES if valid[s]]
        if pts and self._center is None:
            self._center = np.mean(pts, axis=0)
        with self.server.atomic():
            for s in SIDES:
                f, hand = self.frames[s], self.hands[s]
                f.visible = bool(valid[s])
                if valid[s]:
                    pose = np.asarray(frame.wrist_pose[s], dtype=float)
                    R = self.R @ quat_to_matrix(pose[3:])
                    f.position = ANCHOR + self.R @ pose[:3] - self._center
                    f.wxyz = matrix_to_quat(R)
                glove = frame.glove.get(s)
                ok = bool(frame.glove_valid.get(s)) and glove is not None
                hand.visible = ok and bool(valid[s])
                if hand.visible:
                    hand.points = glove_skeleton(s, glove)
