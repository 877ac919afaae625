"""Operator frames to rig commands: wrist IK with clutch, the glove-to-hand map, pinch refinement,
filtering, input guards and per-operator calibration. Knows no device.
"""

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


def __getattr__(name: str):
    """The public names, imported on first use (so importing one module does not load them all)."""
    import importlib

    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_PUBLIC[name]), name)


def __dir__() -> list[str]:
    return sorted(__all__)
