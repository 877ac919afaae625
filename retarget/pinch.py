"""Fingertip refinement for pinches, with Pinocchio forward kinematics of the robot hand.

Joint-space mapping preserves finger *angles*, not fingertip *contact*: human and robot hands differ,
so an operator's thumb-to-index pinch can leave the robot's fingertips centimetres apart. Refinement
closes such pinches:

- **intent**: with a calibrated profile, the glove's normalized angles of the thumb and a finger are
  compared with the operator's own calibrated thumb-to-that-finger pose; the weight rises from 0 to 1
  as they come within ``intent_radius_out`` .. ``intent_radius_in`` (normalized units). Uncalibrated,
  the robot's own thumb-to-fingertip distance is used instead (``engage_distance`` .. ``full_distance``).
  A fist is not a pinch: its finger flexion is far from the pinch pose.
- **closing**: a few damped least-squares steps on the thumb's and that finger's joints bring the two
  fingertip frames to ``contact_distance`` (pads touching), a regularizer keeps the joints near the
  mapped ones, and the result is blended with the mapped joints by the intent weight — so entering
  and leaving a pinch is continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from retarget.operator_frame import GLOVE_ANGLE_NAMES
from robots.layout import HAND_SLICES, joint_limits
from robots.sharpa_wave import FINGERS, HAND_JOINTS, Side, fingertip_links, generated_hand
from robots.urdf_io import urdf_string

PINCH_FINGERS = FINGERS[1:]
_GLOVE_IDX = {
    f: np.array([i for i, n in enumerate(GLOVE_ANGLE_NAMES) if n.startswith(("thumb", f))])
    for f in PINCH_FINGERS
}


@dataclass(frozen=True)
class PinchConfig:
    intent_radius_in: float = 0.10  # normalized glove distance to the pinch pose for full weight
    intent_radius_out: float = 0.30  # ... and beyond which the weight is 0
    engage_distance: float = 0.040  # m, uncalibrated: robot tip distance where refinement starts
    full_distance: float = 0.025  # m, uncalibrated: distance at and below which it acts fully
    contact_distance: float = 0.012  # m, tip-frame distance when the pads touch
    iterations: int = 3  # damped least-squares steps when a pinch starts (1 per frame while it lasts)
    damping: float = 1e-5  # DLS damping (m^2)
    regularization: float = 1e-4  # pull toward the mapped joints (m^2/rad^2)
    enabled: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.contact_distance < self.full_distance < self.engage_distance:
            raise ValueError(
                "need 0 < contact_distance < full_distance < engage_distance, got "
                f"{self.contact_distance}, {self.full_distance}, {self.engage_distance}"
            )
        if not 0 <= self.intent_radius_in < self.intent_radius_out:
            raise ValueError(f"need 0 <= intent_radius_in < intent_radius_out, got {self.intent_radius_in}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")


class PinchRefiner:
    """Refines one hand's 22 joint targets so intended pinches close fingertip to fingertip."""

    def __init__(
        self, side: Side, config: PinchConfig | None = None, pinch_poses: dict[str, np.ndarray] | None = None
    ):
        self.side, self.config = side, config or PinchConfig()
        self.pinch_poses = pinch_poses  # finger -> normalized (20,) glove pose, or None (uncalibrated)
        self.model = pin.buildModelFromXML(urdf_string(generated_hand(side)))
        self.data = self.model.createData()
        names = [f"{side}_{n}" for n in HAND_JOINTS]
        self._qidx = np.array([self.model.idx_qs[self.model.getJointId(n)] for n in names])
        self._vidx = np.array([self.model.idx_vs[self.model.getJointId(n)] for n in names])
        self._tips = [self.model.getFrameId(f) for f in fingertip_links(side)]
        joints_of = {f: np.array([i for i, n in enumerate(HAND_JOINTS) if n.startswith(f)]) for f in FINGERS}
        self._cols = {f: np.concatenate([joints_of["thumb"], joints_of[f]]) for f in PINCH_FINGERS}
        c = self.config
        self._reg = {f: (c.damping + c.regularization) * np.eye(len(v)) for f, v in self._cols.items()}
        lim = joint_limits()
        self.lower, self.upper = lim.lower[HAND_SLICES[side]], lim.upper[HAND_SLICES[side]]
        self._q = pin.neutral(self.model)
        self.last_finger: str | None = None  # the finger refined in the last call, if any
        self.last_gap: tuple[float, float] = (math.nan, math.nan)  # tip distance before, after (m)
        self.last_weight = 0.0
        self._warm: tuple[str, np.ndarray] | None = None  # (finger, last correction) while a pinch lasts

    def fingertips(self, q22: np.ndarray) -> np.ndarray:
        """(5, 3) fingertip positions in the hand's flange frame."""
        self._q[self._qidx] = q22
        pin.forwardKinematics(self.model, self.data, self._q)
        out = np.empty((5, 3))
        for i, f in enumerate(self._tips):
            out[i] = pin.updateFramePlacement(self.model, self.data, f).translation
        return out

    def intent(self, normalized_glove: np.ndarray) -> tuple[str | None, float]:
        """(finger, weight) of the calibrated pinch pose nearest to the normalized glove vector."""
        if not self.pinch_poses:
            return None, 0.0
        c = self.config
        diff = self._pose_matrix - normalized_glove  # (F, 20)
        d2 = np.einsum("fi,fi->f", diff * self._pose_mask, diff) / self._pose_count
        k = int(np.argmin(d2))
        w = (c.intent_radius_out - math.sqrt(float(d2[k]))) / (c.intent_radius_out - c.intent_radius_in)
        return (self._pose_fingers[k], min(1.0, w)) if w > 0 else (None, 0.0)

    @property
    def pinch_poses(self) -> dict[str, np.ndarray] | None:
        return self._pinch_poses

    @pinch_poses.setter
    def pinch_poses(self, poses: dict[str, np.ndarray] | None) -> None:
        self._pinch_poses = poses
        if poses:
            self._pose_fingers = list(poses)
            self._pose_matrix = np.stack([poses[f] for f in self._pose_fingers])
            self._pose_mask = np.zeros_like(self._pose_matrix)
            for i, f in enumerate(self._pose_fingers):
                self._pose_mask[i, _GLOVE_IDX[f]] = 1.0
            self._pose_count = self._pose_mask.sum(axis=1)

    def __call__(self, q22: np.ndarray, normalized_glove: np.ndarray | None = None) -> np.ndarray:
        cfg = self.config
        last_finger = self.last_finger
        self.last_finger, self.last_weight = None, 0.0
        if last_finger is None:
            self._warm = None  # a new pinch starts from the mapped joints
        if not cfg.enabled:
            return q22
        if self.pinch_poses and normalized_glove is not None:
            finger, w = self.intent(normalized_glove)  # cheap: decide before any kinematics
            if finger is None:
                return q22
            k = PINCH_FINGERS.index(finger) + 1
            tips = self.fingertips(q22)
            d0 = float(np.linalg.norm(tips[k] - tips[0]))
        else:
            tips = self.fingertips(q22)
            d = np.linalg.norm(tips[1:] - tips[0], axis=1)
            k = int(np.argmin(d)) + 1
            d0 = float(d[k - 1])
            if d0 >= cfg.engage_distance:
                return q22
            finger = FINGERS[k]
            w = min(1.0, (cfg.engage_distance - d0) / (cfg.engage_distance - cfg.full_distance))
        q = self._close(q22, finger, k)
        self._warm = (finger, q - q22)
        out = q22 + w * (q - q22)
        tips_out = self.fingertips(out)
        self.last_finger, self.last_weight = finger, w
        self.last_gap = (d0, float(np.linalg.norm(tips_out[k] - tips_out[0])))
        return out

    def _close(self, q22: np.ndarray, finger: str, k: int) -> np.ndarray:
        cfg, model, data = self.config, self.model, self.data
        cols = self._cols[finger]
        vcols, reg = self._vidx[cols], self._reg[finger]
        tip_t, tip_f = self._tips[0], self._tips[k]
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        # pinches last many frames: start from the last frame's correction, so few steps suffice
        warm = self._warm is not None and self._warm[0] == finger
        q = np.clip(q22 + self._warm[1], self.lower, self.upper) if warm else q22.copy()  # type: ignore[index]
        for _ in range(1 if warm else cfg.iterations):
            self._q[self._qidx] = q
            pin.forwardKinematics(model, data, self._q)
            gap = (
                pin.updateFramePlacement(model, data, tip_f).translation
                - pin.updateFramePlacement(model, data, tip_t).translation
            )
            dist = math.sqrt(float(gap @ gap))
            if dist < 1e-9 or abs(dist - cfg.contact_distance) < 5e-4:
                break
            err = gap * (1.0 - cfg.contact_distance / dist)  # drive the gap to the contact distance
            J = (
                pin.computeFrameJacobian(model, data, self._q, tip_f, frame)[:3, vcols]
                - pin.computeFrameJacobian(model, data, self._q, tip_t, frame)[:3, vcols]
            )
            b = -J.T @ err - cfg.regularization * (q[cols] - q22[cols])
            q[cols] = np.clip(q[cols] + np.linalg.solve(J.T @ J + reg, b), self.lower[cols], self.upper[cols])
        return q
