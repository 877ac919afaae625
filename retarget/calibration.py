"""Per-operator calibration from held poses: glove ranges, pinch engagement, tracker-to-rig alignment.

The operator holds each pose of :data:`POSES` for a few seconds. Each pose's samples are reduced to a
robust centre (per angle: median after rejecting samples beyond 3 scaled MADs, counted), and:

- ``flat`` gives each glove angle's open value; ``fist`` the closed value of the stretch angles and
  ``spread`` the closed value of the spread angles;
- ``thumb_index`` .. ``thumb_pinky`` are kept as this operator's pinch poses: when the glove comes
  near one of them, fingertip refinement closes that pinch on the robot hand (see ``retarget.pinch``);
- ``wrist_neutral`` (wrists held as the robot's home: palms forward, fingers down) gives the rotation
  from the tracking space to the rig frame, averaged over both hands.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from retarget.hand_map import SPREAD_INDICES
from retarget.operator_frame import N_GLOVE, SIDES
from retarget.profile import CalibrationProfile, HandCalibration, ProfileError
from retarget.wrist_ik import WristIK
from robots.layout import ARM_SLICES
from robots.rig_description import RigDescription, home_configuration
from robots.rotations import matrix_to_quat, quat_to_matrix

POSES: tuple[tuple[str, str], ...] = (
    ("flat", "Hold both hands flat, fingers straight and together."),
    ("fist", "Make a tight fist with both hands, thumbs over the fingers."),
    ("spread", "Spread all fingers of both hands as wide as you can."),
    ("thumb_index", "Touch the thumb tip to the index fingertip, both hands."),
    ("thumb_middle", "Touch the thumb tip to the middle fingertip, both hands."),
    ("thumb_ring", "Touch the thumb tip to the ring fingertip, both hands."),
    ("thumb_pinky", "Touch the thumb tip to the pinky fingertip, both hands."),
    ("wrist_neutral", "Hold both wrists still in front of you: palms facing forward, fingers pointing down."),
)
POSE_NAMES = tuple(p for p, _ in POSES)
MIN_SAMPLES = 10


def robust_center(samples: np.ndarray) -> tuple[np.ndarray, int]:
    """Per-column median after dropping samples beyond 3 scaled MADs; returns (centre, rejected rows)."""
    x = np.asarray(samples, dtype=float)
    med = np.median(x, axis=0)
    mad = 1.4826 * np.median(np.abs(x - med), axis=0)
    tol = 3 * np.maximum(mad, 1e-6)
    keep = np.all(np.abs(x - med) <= tol, axis=1)
    if keep.sum() < max(3, len(x) // 2):  # too noisy to trust the rejection: keep everything
        keep[:] = True
    return np.median(x[keep], axis=0), int((~keep).sum())


def _mean_rotation(rotations: list[np.ndarray]) -> np.ndarray:
    qs = [matrix_to_quat(R) for R in rotations]
    ref = qs[0]
    acc = sum((q if q @ ref >= 0 else -q) for q in qs)
    return quat_to_matrix(acc / np.linalg.norm(acc))


@dataclass
class Calibrator:
    """Collects pose segments and computes a :class:`CalibrationProfile`."""

    operator: str
    description: RigDescription = field(default_factory=RigDescription)
    glove: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # pose -> side -> (N, 20) rad
    wrist: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # pose -> side -> (N, 7)
    rejected: dict[str, int] = field(default_factory=dict)  # "pose/side/kind" -> rejected samples

    def add(
        self, pose: str, side: str, glove_rad: np.ndarray | None = None, wrist: np.ndarray | None = None
    ) -> None:
        if pose not in POSE_NAMES:
            raise ProfileError(f"unknown calibration pose {pose!r}; expected one of {POSE_NAMES}")
        if side not in SIDES:
            raise ProfileError(f"side must be 'left' or 'right', got {side!r}")
        if glove_rad is not None:
            g = np.asarray(glove_rad, dtype=float).reshape(-1, N_GLOVE)
            self.glove.setdefault(pose, {})[side] = g[np.all(np.isfinite(g), axis=1)]
        if wrist is not None:
            w = np.asarray(wrist, dtype=float).reshape(-1, 7)
            self.wrist.setdefault(pose, {})[side] = w[np.all(np.isfinite(w), axis=1)]

    def _center(self, pose: str, side: str, kind: str) -> np.ndarray:
        store = self.glove if kind == "glove" else self.wrist
        samples = store.get(pose, {}).get(side)
        if samples is None or len(samples) < MIN_SAMPLES:
            n = 0 if samples is None else len(samples)
            raise ProfileError(
                f"pose '{pose}' has {n} valid {kind} samples for the {side} hand (need {MIN_SAMPLES})"
            )
        center, rej = robust_center(samples)
        self.rejected[f"{pose}/{side}/{kind}"] = rej
        return center

    def compute(self, source: str = "calibration") -> CalibrationProfile:
        hands = {}
        for side in SIDES:
            flat = self._center("flat", side, "glove")
            fist = self._center("fist", side, "glove")
            spread = self._center("spread", side, "glove")
            closed = fist.copy()
            closed[SPREAD_INDICES] = spread[SPREAD_INDICES]
            try:
                hands[side] = HandCalibration(flat, closed)
            except ProfileError as exc:
                raise ProfileError(f"{side} hand: {exc} (was the glove worn and the pose held?)") from None
        profile = CalibrationProfile(self.operator, hands, source=source)
        # pinch engagement from the thumb-to-finger poses, through the new ranges
        pinch: dict[str, np.ndarray] = {}
        for finger in ("index", "middle", "ring", "pinky"):
            pose = f"thumb_{finger}"
            # the glove poses are per side, the pinch pose is per operator: average the two hands
            centers = [
                self._center(pose, side, "glove") for side in SIDES if side in self.glove.get(pose, {})
            ]
            if centers:
                pinch[finger] = np.mean(centers, axis=0)
        profile.pinch_poses = pinch or None
        # tracking-space -> rig rotation from the neutral wrists
        if "wrist_neutral" in self.wrist:
            home = home_configuration()
            estimates = []
            for side in SIDES:
                if side not in self.wrist["wrist_neutral"]:
                    continue
                c = self._center("wrist_neutral", side, "wrist")
                R_tracking_wrist = quat_to_matrix(c[3:] / np.linalg.norm(c[3:]))
                ik = WristIK(side, self.description)
                R_rig_wrist = ik.fk(home[ARM_SLICES[side]])[:3, :3]
                estimates.append(R_rig_wrist @ R_tracking_wrist.T)
            if estimates:
                profile.R_rig_tracking = _mean_rotation(estimates)
        return profile

    def summary(self) -> str:
        rej = sum(self.rejected.values())
        parts = [
            f"{len(self.glove)} glove poses",
            f"{len(self.wrist)} wrist poses",
            f"{rej} outlier samples rejected",
        ]
        return ", ".join(parts)
