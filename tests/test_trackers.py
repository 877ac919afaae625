"""VIVE tracker sources at their libraries' documented Python API boundary (no SteamVR, no hardware).

The fakes implement exactly the calls the sources make: pyopenvr's ``init``,
``getDeviceToAbsoluteTrackingPose``, ``getTrackedDeviceClass``, ``getStringTrackedDeviceProperty``;
pysurvive's ``SimpleContext``, ``Running``, ``NextUpdated``, ``Name``, ``Pose``.
"""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from robots.rotations import quat_to_matrix, rpy_to_matrix
from teleop.operator_state import OperatorState
from teleop.vive import OpenVRTrackerSource, SurviveTrackerSource, TrackerLibraryMissingError


class _Pose:
    def __init__(self, m34, valid=True, connected=True):
        self.mDeviceToAbsoluteTracking = m34
        self.bPoseIsValid = valid
        self.bDeviceIsConnected = connected


def _fake_openvr(poses, classes, serials):
    vr = types.ModuleType("openvr")
    vr.VRApplication_Other = 3
    vr.TrackingUniverseStanding = 1
    vr.k_unMaxTrackedDeviceCount = 64
    vr.TrackedDeviceClass_GenericTracker = 3
    vr.Prop_SerialNumber_String = 1002
    calls = []

    class System:
        def getDeviceToAbsoluteTrackingPose(self, universe, predict, count):
            calls.append(("poses", universe, predict, count))
            return poses

        def getTrackedDeviceClass(self, i):
            return classes[i]

        def getStringTrackedDeviceProperty(self, i, prop):
            assert prop == vr.Prop_SerialNumber_String
            return serials[i]

    vr.init = lambda app: calls.append(("init", app)) or System()
    vr.shutdown = lambda: calls.append(("shutdown",))
    vr.calls = calls
    return vr


def _m34(R, p):
    return [[*R[r], p[r]] for r in range(3)]


def test_openvr_source_assigns_sides_by_serial(monkeypatch):
    R_l, R_r = rpy_to_matrix([0.1, 0.2, 0.3]), rpy_to_matrix([-0.3, 0.0, 1.0])
    poses = [
        _Pose(_m34(np.eye(3), [0, 0, 0])),  # the HMD slot (not a tracker)
        _Pose(_m34(R_r, [0.4, -0.2, 1.0])),
        _Pose(_m34(R_l, [0.4, 0.2, 1.1]), valid=False),
        _Pose(_m34(np.eye(3), [9, 9, 9])),  # a tracker nobody configured
    ]
    vr = _fake_openvr(poses, classes=[1, 3, 3, 3], serials=["HMD", "LHR-R", "LHR-L", "LHR-X"])
    monkeypatch.setitem(sys.modules, "openvr", vr)
    state = OperatorState()
    src = OpenVRTrackerSource({"LHR-L": "left", "LHR-R": "right"}, state, rate_hz=250)
    src._open()
    src.poll_once()
    src._close()
    f = state.snapshot()
    assert vr.calls[0] == ("init", vr.VRApplication_Other) and vr.calls[-1] == ("shutdown",)
    assert vr.calls[1] == ("poses", vr.TrackingUniverseStanding, 0, 64)
    np.testing.assert_allclose(f.wrist_pose["right"][:3], [0.4, -0.2, 1.0])
    np.testing.assert_allclose(quat_to_matrix(f.wrist_pose["right"][3:]), R_r, atol=1e-12)
    assert f.wrist_valid["right"] and not f.wrist_valid["left"]
    assert src.counts["invalid"] == 1 and src.counts["unknown_serial"] == 1


def test_survive_source_reads_pose_and_rotation_order(monkeypatch):
    mod = types.ModuleType("pysurvive")

    class Obj:  # pysurvive.SimpleObject: ``ptr`` is the SurviveSimpleObject* the C calls take
        def __init__(self, codename, serial, pos, rot):
            self._n, self._p = codename, types.SimpleNamespace(Pos=pos, Rot=rot)
            self.ptr = types.SimpleNamespace(serial=serial)

        def Name(self):
            return self._n

        def Pose(self):
            return self._p, 12.5

    class Ctx:
        def __init__(self, argv):
            self.queue = [
                Obj(b"T20", b"LHR-0DFD738C", [0.1, 0.2, 0.3], [1.0, 0.0, 0.0, 0.0]),
                Obj(b"WM0", b"LHR-FFFF0001", [1, 2, 3], [0, 1, 0, 0]),
            ]

        def Running(self):
            return True

        def NextUpdated(self):
            return self.queue.pop(0) if self.queue else None

    mod.SimpleContext = Ctx
    mod.survive_simple_serial_number = lambda ptr: ptr.serial  # const char* (bytes) from the C API
    monkeypatch.setitem(sys.modules, "pysurvive", mod)
    state = OperatorState()
    # matched by serial: the codename T20 would name whichever tracker enumerated first
    src = SurviveTrackerSource({"LHR-0DFD738C": "left", "T20": "right"}, state)
    src._open()
    src.poll_once()
    f = state.snapshot()
    np.testing.assert_allclose(f.wrist_pose["left"], [0.1, 0.2, 0.3, 1, 0, 0, 0])
    assert src.counts["unknown_serial"] == 1 and f.wrist_pose["right"] is None


def test_missing_libraries_name_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "openvr", None)  # import fails
    with pytest.raises(TrackerLibraryMissingError, match=r"lima-toolkit\[hardware\]"):
        OpenVRTrackerSource({"a": "left"}).start()
    monkeypatch.setitem(sys.modules, "pysurvive", None)
    with pytest.raises(TrackerLibraryMissingError, match="pysurvive"):
        SurviveTrackerSource({"a": "left"}).start()
    with pytest.raises(ValueError, match="'left' or 'right'"):
        OpenVRTrackerSource({"a": "middle"})
