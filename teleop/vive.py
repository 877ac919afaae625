"""VIVE Trackers through OpenVR (pyopenvr, SteamVR's null driver: no headset needed) or libsurvive
(pysurvive), behind one source interface. Both libraries are imported only when a source starts, with
a clear message when missing. Left and right are assigned by tracker serial number.
"""

from __future__ import annotations

import time

import numpy as np

from robots.errors import ConfigError
from robots.rotations import matrix_to_quat
from teleop.errors import TrackerLibraryMissingError
from teleop.operator_state import OperatorState
from teleop.sources import ThreadedSource

_EXTRA_HINT = "install the hardware extra: pip install 'lima-toolkit[hardware]'"


class _TrackerSource(ThreadedSource):
    """Polls a tracking library on its own thread and writes wrist poses into the state."""

    def __init__(self, serials: dict[str, str], state: OperatorState | None = None, rate_hz: float = 250.0):
        super().__init__(state)
        bad = {v for v in serials.values()} - {"left", "right"}
        if bad:
            raise ConfigError(f"serial map values must be 'left' or 'right', got {sorted(bad)}")
        if rate_hz <= 0:
            raise ConfigError(f"rate_hz must be > 0, got {rate_hz}")
        self.serials, self.rate_hz = dict(serials), rate_hz
        self.counts = {"polls": 0, "invalid": 0, "unknown_serial": 0}

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.is_set():
            self.poll_once()
            self._stop.wait(period)

    def poll_once(self) -> None:
        """Read every tracker once and write the poses into the state."""
        raise NotImplementedError


class OpenVRTrackerSource(_TrackerSource):
    """Reads tracker poses with ``openvr`` (SteamVR runtime; the null HMD driver suffices)."""

    def _open(self) -> None:
        try:
            import openvr  # type: ignore[import-not-found]
        except ImportError as exc:
            msg = f"OpenVR trackers need the 'openvr' package; {_EXTRA_HINT}"
            raise TrackerLibraryMissingError(msg) from exc
        self._vr = openvr
        self._system = openvr.init(openvr.VRApplication_Other)
        self._index: dict[int, str] = {}

    def _close(self) -> None:
        if getattr(self, "_vr", None) is not None:
            self._vr.shutdown()
            self._vr = None

    def _side_of(self, i: int) -> str | None:
        if i not in self._index:
            vr = self._vr
            if self._system.getTrackedDeviceClass(i) != vr.TrackedDeviceClass_GenericTracker:
                return None
            serial = self._system.getStringTrackedDeviceProperty(i, vr.Prop_SerialNumber_String)
            if serial not in self.serials:
                self.counts["unknown_serial"] += 1
                return None
            self._index[i] = self.serials[serial]
        return self._index[i]

    def poll_once(self) -> None:
        vr = self._vr
        poses = self._system.getDeviceToAbsoluteTrackingPose(
            vr.TrackingUniverseStanding, 0, vr.k_unMaxTrackedDeviceCount
        )
        t = time.monotonic_ns()
        self.counts["polls"] += 1
        for i in range(len(poses)):
            p = poses[i]
            if not p.bDeviceIsConnected:
                continue
            side = self._side_of(i)
            if side is None:
                continue
            m = np.array(
                [[p.mDeviceToAbsoluteTracking[r][c] for c in range(4)] for r in range(3)], dtype=float
            )
            valid = bool(p.bPoseIsValid)
            self.counts["invalid"] += int(not valid)
            self.state.update_wrist(side, np.concatenate([m[:, 3], matrix_to_quat(m[:, :3])]), valid, t_ns=t)


class SurviveTrackerSource(_TrackerSource):
    """Reads tracker poses with libsurvive's Python bindings (``pysurvive``), no SteamVR needed."""

    def _open(self) -> None:
        try:
            import pysurvive  # type: ignore[import-not-found]
        except ImportError as exc:
            raise TrackerLibraryMissingError(
                f"libsurvive trackers need the 'pysurvive' package; {_EXTRA_HINT}"
            ) from exc
        self._lib = pysurvive
        self._ctx = pysurvive.SimpleContext([])

    def _close(self) -> None:
        self._ctx = None

    def _serial_of(self, obj) -> str:
        """The tracker's serial number. Not ``obj.Name()``: that is a codename (``T20``, ``WM0``) ranked by
        enumeration order, which changes when devices are added and can swap left and right."""
        raw = self._lib.survive_simple_serial_number(obj.ptr)
        return raw.decode() if isinstance(raw, bytes) else str(raw)

    def poll_once(self) -> None:
        ctx = self._ctx
        if ctx is None or not ctx.Running():
            return
        self.counts["polls"] += 1
        while (obj := ctx.NextUpdated()) is not None:
            side = self.serials.get(self._serial_of(obj))
            if side is None:
                self.counts["unknown_serial"] += 1
                continue
            pose, _timecode = obj.Pose()
            xyz = [pose.Pos[0], pose.Pos[1], pose.Pos[2]]
            wxyz = [pose.Rot[0], pose.Rot[1], pose.Rot[2], pose.Rot[3]]
            self.state.update_wrist(side, np.array(xyz + wxyz, dtype=float), True, t_ns=time.monotonic_ns())
