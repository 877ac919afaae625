"""Per-operator calibration profiles: glove ranges and tracker-to-rig alignment, versioned JSON.

A profile says, per hand, which glove angle (rad) the operator reaches with a flat open hand and with a
fist (or full spread, for the spread angles), and how the tracking space is turned relative to the rig
base frame. Loading checks every field and names the one that is missing or malformed.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from retarget.errors import ProfileError
from retarget.operator_frame import GLOVE_ANGLE_NAMES, N_GLOVE, SIDES

PROFILE_VERSION = 1
_PINCH_FINGERS = ("index", "middle", "ring", "pinky")

# Manus ergonomics angles of a typical hand (deg): flat open hand and full fist / full spread. Used
# until an operator is calibrated.
_DEFAULT_OPEN_DEG = [0, 0, 0, 0] + [0, 0, 0, 0] * 4
_DEFAULT_CLOSED_DEG = [35, 60, 55, 70] + [-20, 85, 100, 70] * 2 + [20, 85, 100, 70] * 2


@dataclass
class HandCalibration:
    """Glove angle ranges of one hand (rad), in GLOVE_ANGLE_NAMES order."""

    open: np.ndarray  # (20,) angles with the hand flat and fingers together
    closed: np.ndarray  # (20,) angles in a fist (stretch angles) or full spread (spread angles)

    def __post_init__(self) -> None:
        self.open = np.asarray(self.open, dtype=float)
        self.closed = np.asarray(self.closed, dtype=float)
        for name in ("open", "closed"):
            arr = getattr(self, name)
            if arr.shape != (N_GLOVE,) or not np.all(np.isfinite(arr)):
                raise ProfileError(
                    f"hand calibration '{name}' must be {N_GLOVE} finite angles, got {arr.shape}"
                )
        span = np.abs(self.closed - self.open)
        bad = np.flatnonzero(span < np.deg2rad(2.0))
        if bad.size:
            raise ProfileError(
                f"glove ranges are degenerate (< 2 deg) for {[GLOVE_ANGLE_NAMES[i] for i in bad]}"
            )


@dataclass
class CalibrationProfile:
    """Everything operator-specific the retargeter needs."""

    operator: str  # who this profile belongs to
    hands: dict[str, HandCalibration]  # side -> glove ranges
    R_rig_tracking: np.ndarray = field(
        default_factory=lambda: np.eye(3)
    )  # tracking-space axes in the rig frame
    motion_scale: float = 1.0  # operator wrist displacement -> robot wrist displacement
    pinch_poses: dict[str, np.ndarray] | None = None  # finger -> (20,) glove angles (rad) of thumb-to-finger
    created: str = field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%S"))  # local time, ISO 8601
    source: str = "default"  # how it was made (default, a live session, a recording path)
    version: int = PROFILE_VERSION

    def __post_init__(self) -> None:
        self.R_rig_tracking = np.asarray(self.R_rig_tracking, dtype=float)
        R = self.R_rig_tracking
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ProfileError(f"R_rig_tracking must be a 3x3 rotation matrix, got {R.tolist()}")
        if not 0.05 <= self.motion_scale <= 10:
            raise ProfileError(f"motion_scale must be in [0.05, 10], got {self.motion_scale}")
        if self.pinch_poses is not None:
            self.pinch_poses = {str(f): np.asarray(v, dtype=float) for f, v in self.pinch_poses.items()}
            for f, v in self.pinch_poses.items():
                if f not in _PINCH_FINGERS or v.shape != (N_GLOVE,) or not np.all(np.isfinite(v)):
                    raise ProfileError(
                        f"pinch_poses must map index..pinky to {N_GLOVE} finite angles; bad {f!r}"
                    )
        if set(self.hands) != set(SIDES):
            raise ProfileError(f"hands must have 'left' and 'right', got {sorted(self.hands)}")

    @classmethod
    def default(cls, operator: str = "default") -> CalibrationProfile:
        hand = HandCalibration(np.deg2rad(_DEFAULT_OPEN_DEG), np.deg2rad(_DEFAULT_CLOSED_DEG))
        return cls(operator, {s: HandCalibration(hand.open.copy(), hand.closed.copy()) for s in SIDES})

    def to_json(self) -> dict:
        return {
            "version": self.version,
            "operator": self.operator,
            "created": self.created,
            "source": self.source,
            "motion_scale": self.motion_scale,
            "pinch_poses": None
            if self.pinch_poses is None
            else {f: v.tolist() for f, v in self.pinch_poses.items()},
            "R_rig_tracking": self.R_rig_tracking.tolist(),
            "glove_angle_names": list(GLOVE_ANGLE_NAMES),
            "hands": {
                s: {"open": h.open.tolist(), "closed": h.closed.tolist()} for s, h in self.hands.items()
            },
        }

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=2) + "\n")
        tmp.replace(path)  # atomic: a crash never leaves half a profile
        return path

    @classmethod
    def from_json(cls, data: dict, where: str = "profile") -> CalibrationProfile:
        def need(obj: dict, key: str, ctx: str):
            if not isinstance(obj, dict) or key not in obj:
                raise ProfileError(f"{where}: missing field '{ctx}{key}'")
            return obj[key]

        version = need(data, "version", "")
        if version != PROFILE_VERSION:
            raise ProfileError(
                f"{where}: field 'version' is {version!r}; this toolkit reads version {PROFILE_VERSION}"
            )
        names = need(data, "glove_angle_names", "")
        if list(names) != list(GLOVE_ANGLE_NAMES):
            raise ProfileError(
                f"{where}: field 'glove_angle_names' does not match the Manus ergonomics order"
            )
        hands = {}
        for side in SIDES:
            h = need(need(data, "hands", ""), side, "hands.")
            try:
                hands[side] = HandCalibration(
                    need(h, "open", f"hands.{side}."), need(h, "closed", f"hands.{side}.")
                )
            except (TypeError, ValueError) as exc:
                raise ProfileError(f"{where}: field 'hands.{side}': {exc}") from None
        try:
            return cls(
                operator=str(need(data, "operator", "")),
                hands=hands,
                R_rig_tracking=np.asarray(need(data, "R_rig_tracking", ""), dtype=float),
                motion_scale=float(need(data, "motion_scale", "")),
                pinch_poses=data.get("pinch_poses"),
                created=str(data.get("created", "")),
                source=str(data.get("source", "")),
            )
        except ProfileError as exc:
            raise ProfileError(f"{where}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ProfileError(f"{where}: malformed field: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> CalibrationProfile:
        path = Path(path)
        if not path.is_file():
            raise ProfileError(f"calibration profile {str(path)!r} does not exist")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ProfileError(f"{path}: not valid JSON ({exc})") from None
        return cls.from_json(data, where=str(path))
