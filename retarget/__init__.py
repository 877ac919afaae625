"""Operator frames to rig commands: wrist IK with clutch, the glove-to-hand map, pinch refinement,
filtering, input guards and per-operator calibration. Knows no device.
"""

from robots.lazy_exports import lazy_exports

_PUBLIC = {
    "OperatorFrame": "retarget.operator_frame",
    "Retargeter": "retarget.retargeter",
    "RetargetConfig": "retarget.retargeter",
    "RetargetResult": "retarget.retargeter",
    "CalibrationProfile": "retarget.profile",
    "Calibrator": "retarget.calibration",
    "WristIK": "retarget.wrist_ik",
    "WristIKConfig": "retarget.wrist_ik",
    "ChainError": "retarget.errors",
    "OperatorFrameError": "retarget.errors",
    "ProfileError": "retarget.errors",
}
__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC)
