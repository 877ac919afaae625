"""Joint-space hand retargeting: 20 Manus glove angles -> the 22 SharpaWave joints.

Each glove angle is first normalized with the operator's calibration (0 = flat open hand, 1 = fist;
spread angles are signed, -1..1 around the relaxed hand), then a fixed linear map turns the 20
normalized values into 22 joint targets, which are clamped to the hand's limits:

- index..pinky: Spread -> MCP_AA, MCPStretch -> MCP_FE, PIPStretch -> PIP, DIPStretch -> DIP;
- thumb (4 glove angles, 5 joints): MCPStretch -> CMC_FE, MCPSpread -> CMC_AA, with a coupling into
  MCP_AA (the joint the glove does not measure), PIPStretch -> MCP_FE, DIPStretch -> IP;
- pinky_CMC (not measured either) follows pinky MCPStretch and Spread (palm cupping).

Spread signs are derived from the hand's own kinematics (which way +MCP_AA moves each fingertip), so
left and right hands and a replaced hand model stay consistent. Evaluating the map is one 22x20
matrix-vector product.
"""

from __future__ import annotations

import numpy as np

from retarget.operator_frame import GLOVE_ANGLE_NAMES, N_GLOVE
from retarget.profile import HandCalibration
from robots.layout import HAND_SLICES, joint_limits
from robots.sharpa_wave import HAND_JOINTS, Side, generated_hand

_FINGERS4 = ("index", "middle", "ring", "pinky")
# Fraction of each joint's range the matching glove angle drives at full flexion.
_FLEX_GAIN = {"MCP_FE": 1.0, "PIP": 0.95, "DIP": 0.9}
_THUMB = {"CMC_FE": 0.75, "MCP_FE": 0.8, "IP": 0.8}
_THUMB_AA_COUPLING = 0.5  # thumb MCP_AA moves with CMC_AA at this fraction of its range
_PINKY_CMC = {"MCPStretch": 0.6, "Spread": 0.4}  # shares of pinky_CMC's range
# At the calibrated spread pose (normalized spread +1, fingers fanned out) each finger's MCP_AA moves
# toward the thumb (+) or away from it (-), by this fraction of its range.
_SPREAD_TOWARD_THUMB = {"index": 1.0, "middle": 0.3, "ring": -0.6, "pinky": -1.0}
SPREAD_INDICES = np.array([i for i, n in enumerate(GLOVE_ANGLE_NAMES) if "Spread" in n])


def _spread_signs(side: Side) -> dict[str, float]:
    """Sign of +MCP_AA motion toward the thumb, per finger, from the hand's forward kinematics."""
    hand = generated_hand(side)
    fk0 = hand.forward_kinematics({})
    thumb_y = np.sign(fk0[f"{side}_thumb_MC"][1, 3])  # thumb side of the palm
    signs = {}
    for f in _FINGERS4:
        tip0 = fk0[f"{side}_{f}_fingertip"][:3, 3]
        tip1 = hand.forward_kinematics({f"{side}_{f}_MCP_AA": 0.1})[f"{side}_{f}_fingertip"][:3, 3]
        signs[f] = float(np.sign((tip1 - tip0)[1]) * thumb_y)
    return signs


def build_map(side: Side) -> tuple[np.ndarray, np.ndarray]:
    """(M, base): joint targets = base + M @ normalized_glove, before clamping."""
    lim = joint_limits()
    lo, hi = lim.lower[HAND_SLICES[side]], lim.upper[HAND_SLICES[side]]
    M = np.zeros((len(HAND_JOINTS), N_GLOVE))
    base = np.clip(np.zeros(len(HAND_JOINTS)), lo, hi)
    g = {n: i for i, n in enumerate(GLOVE_ANGLE_NAMES)}
    j = {n: i for i, n in enumerate(HAND_JOINTS)}
    signs = _spread_signs(side)
    for f in _FINGERS4:
        for joint, gain in _FLEX_GAIN.items():
            glove = {"MCP_FE": "MCPStretch", "PIP": "PIPStretch", "DIP": "DIPStretch"}[joint]
            k = j[f"{f}_{joint}"]
            M[k, g[f"{f}_{glove}"]] = gain * hi[k]
        k = j[f"{f}_MCP_AA"]
        M[k, g[f"{f}_Spread"]] = _SPREAD_TOWARD_THUMB[f] * signs[f] * hi[k]
    M[j["thumb_CMC_FE"], g["thumb_MCPStretch"]] = _THUMB["CMC_FE"] * hi[j["thumb_CMC_FE"]]
    M[j["thumb_MCP_FE"], g["thumb_PIPStretch"]] = _THUMB["MCP_FE"] * hi[j["thumb_MCP_FE"]]
    M[j["thumb_IP"], g["thumb_DIPStretch"]] = _THUMB["IP"] * hi[j["thumb_IP"]]
    M[j["thumb_CMC_AA"], g["thumb_MCPSpread"]] = hi[j["thumb_CMC_AA"]]
    M[j["thumb_MCP_AA"], g["thumb_MCPSpread"]] = _THUMB_AA_COUPLING * hi[j["thumb_MCP_AA"]]
    k = j["pinky_CMC"]
    M[k, g["pinky_MCPStretch"]] = _PINKY_CMC["MCPStretch"] * hi[k]
    M[k, g["pinky_Spread"]] = _PINKY_CMC["Spread"] * hi[k]
    return M, base


class HandRetargeter:
    """One hand's glove-to-joint map with the operator's calibration."""

    def __init__(self, side: Side, calibration: HandCalibration):
        self.side = side
        lim = joint_limits()
        self.lower, self.upper = lim.lower[HAND_SLICES[side]], lim.upper[HAND_SLICES[side]]
        self.M, self.base = build_map(side)
        self.set_calibration(calibration)

    def set_calibration(self, calibration: HandCalibration) -> None:
        self.open = calibration.open.copy()
        self.span = calibration.closed - calibration.open
        self.lo = np.zeros(N_GLOVE)  # the normalized lower bound per glove angle
        self.lo[SPREAD_INDICES] = -1.0  # spread may go both ways around the relaxed hand

    def normalize(self, angles: np.ndarray) -> np.ndarray:
        """Glove angles (rad) -> normalized flexion in [0, 1] (spread in [-1, 1])."""
        return ((angles - self.open) / self.span).clip(self.lo, 1.0)

    def joints(self, normalized: np.ndarray) -> np.ndarray:
        """22 joint targets within limits from normalized glove values."""
        return (self.base + self.M @ normalized).clip(self.lower, self.upper)

    def __call__(self, angles: np.ndarray) -> tuple[np.ndarray, int]:
        """22 joint targets within limits, and how many of them were clamped."""
        raw = self.base + self.M @ self.normalize(angles)
        q = np.clip(raw, self.lower, self.upper)
        return q, int(np.count_nonzero(q != raw))
