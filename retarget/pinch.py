"""Fingertip refinement for pinches, with Pinocchio forward kinematics of the hand.

Joint-space mapping preserves finger *angles*, not fingertip *contact*: human and robot hands differ, so
an operator's thumb-to-index pinch can leave the robot's fingertips centimetres apart. When the mapped
thumb tip comes within ``engage_distance`` of another fingertip, a few damped least-squares steps on the
thumb's and that finger's joints pull the two tips to ``contact_distance`` (pads touching), while a
regularizer keeps the joints near the mapped ones. The pull fades in linearly between
``engage_distance`` and ``full_distance``, so entering and leaving a pinch never jumps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robots.layout import HAND_SLICES, joint_limits
from robots.sharpa_wave import FINGERS, HAND_JOINTS, Side, fingertip_links, generated_hand
from robots.urdf_io import urdf_string


@dataclass(frozen=True)
class PinchConfig:
    engage_distance: float = 0.040  # m, thumb-finger tip distance where refinement starts to act
    full_distance: float = 0.025  # m, distance at and below which it acts fully
    contact_distance: float = 0.012  # m, tip-frame distance when the pads touch
    iterations: int = 4  # damped least-squares steps per frame
    damping: float = 1e-4  # DLS damping (m^2)
    regularization: float = 0.002  # pull toward the mapped joints (m^2/rad^2 relative weight)
    enabled: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.contact_distance < self.full_distance < self.engage_distance:
            raise ValueError(
                "need 0 < contact_distance < full_distance < engage_distance, got "
                f"{self.contact_distance}, {self.full_distance}, {self.engage_distance}"
            )
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")


class PinchRefiner:
    """Refines one hand's 22 joint targets so intended pinches close fingertip to fingertip."""

    def __init__(self, side: Side, config: PinchConfig | None = None):
        self.side, self.config = side, config or PinchConfig()
        self.model = pin.buildModelFromXML(urdf_string(generated_hand(side)))
        self.data = self.model.createData()
        names = [f"{side}_{n}" for n in HAND_JOINTS]
        self._qidx = np.array([self.model.idx_qs[self.model.getJointId(n)] for n in names])
        self._vidx = np.array([self.model.idx_vs[self.model.getJointId(n)] for n in names])
        self._tips = [self.model.getFrameId(f) for f in fingertip_links(side)]
        self._finger_joints = {
            f: np.array([i for i, n in enumerate(HAND_JOINTS) if n.startswith(f)]) for f in FINGERS
        }
        lim = joint_limits()
        self.lower, self.upper = lim.lower[HAND_SLICES[side]], lim.upper[HAND_SLICES[side]]
        self._q = pin.neutral(self.model)
        self.last_finger: str | None = None  # the finger refined in the last call, if any
        self.last_gap: tuple[float, float] = (np.nan, np.nan)  # tip distance before, after (m)

    def fingertips(self, q22: np.ndarray) -> np.ndarray:
        """(5, 3) fingertip positions in the hand's flange frame."""
        self._q[self._qidx] = q22
        pin.forwardKinematics(self.model, self.data, self._q)
        return np.stack([pin.updateFramePlacement(self.model, self.data, f).translation for f in self._tips])

    def __call__(self, q22: np.ndarray) -> np.ndarray:
        cfg = self.config
        self.last_finger = None
        if not cfg.enabled:
            return q22
        tips = self.fingertips(q22)
        d = np.linalg.norm(tips[1:] - tips[0], axis=1)
        k = int(np.argmin(d))
        if d[k] >= cfg.engage_distance:
            return q22
        finger = FINGERS[k + 1]
        w = float(np.clip((cfg.engage_distance - d[k]) / (cfg.engage_distance - cfg.full_distance), 0.0, 1.0))
        cols = np.concatenate([self._finger_joints["thumb"], self._finger_joints[finger]])
        q = q22.copy()
        tip_t, tip_f = self._tips[0], self._tips[k + 1]
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for _ in range(cfg.iterations):
            self._q[self._qidx] = q
            pin.computeJointJacobians(self.model, self.data, self._q)
            pin.updateFramePlacements(self.model, self.data)
            p_t = self.data.oMf[tip_t].translation
            p_f = self.data.oMf[tip_f].translation
            gap = p_f - p_t
            dist = float(np.linalg.norm(gap))
            if dist < 1e-9:
                break
            # drive the gap vector to the contact distance along its own direction
            err = gap * (1.0 - cfg.contact_distance / dist)
            J = (
                pin.getFrameJacobian(self.model, self.data, tip_f, frame)[:3]
                - pin.getFrameJacobian(self.model, self.data, tip_t, frame)[:3]
            )[:, self._vidx[cols]]
            A = J.T @ J + cfg.damping * np.eye(len(cols)) + cfg.regularization * np.eye(len(cols))
            b = -J.T @ err - cfg.regularization * (q[cols] - q22[cols])
            q[cols] = np.clip(q[cols] + np.linalg.solve(A, b), self.lower[cols], self.upper[cols])
        out = q22 + w * (q - q22)
        self.last_finger = finger
        tips_out = self.fingertips(out)
        after = np.linalg.norm(tips_out[k + 1] - tips_out[0])
        self.last_gap = (float(d[k]), float(after))
        return out
