"""RealSense D435 colour streams through pyrealsense2, one camera per rig view, assigned by serial number.

Each camera's colour sensor is opened directly (``sensor.open(profile)``, ``sensor.start(callback)``),
so the same path serves a USB device from the librealsense context and a ``software_device`` whose
synthetic frames go through the real library in tests. The callback runs on librealsense's thread: it
copies the pixels, stamps host receipt time (``time.monotonic_ns()``) and keeps the device's own time
stamp (ms, with its domain: hardware clock, global time or system time) beside it. Gaps in the frame
counter are counted as dropped frames. A camera that stops delivering (its newest frame older than
``stale_after_s``) is counted and reported as stale: :meth:`RealSenseCameras.frames` then raises
:class:`~robots.errors.DeviceTimeoutError` naming it, instead of handing out its last image
again and again.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robots.errors import ConfigError, DeviceError, DeviceTimeoutError
from robots.hardware_import import import_hardware


def _rs():
    return import_hardware("pyrealsense2", "the RealSense cameras")


@dataclass(frozen=True)
class CameraFrame:
    """One colour image with both clocks."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    t_ns: int  # host receipt, time.monotonic_ns()
    device_t_ms: float  # the camera's time stamp, ms
    device_t_domain: str  # hardware_clock | global_time | system_time
    frame_number: int


@dataclass
class CameraCounters:
    frames: int = 0
    dropped: int = 0  # missing frame numbers
    bad_frames: int = 0  # frames of the wrong size or format
    stale: int = 0  # reads that found the newest frame older than stale_after_s


def find_device(serial: str):
    """The connected RealSense device with this serial number."""
    rs = _rs()
    devices = rs.context().query_devices()
    found = [d.get_info(rs.camera_info.serial_number) for d in devices]
    for d in devices:
        if d.get_info(rs.camera_info.serial_number) == serial:
            return d
    raise DeviceError(f"no RealSense camera with serial {serial!r} is connected (found: {found or 'none'})")


class RealSenseCamera:
    """One colour stream."""

    def __init__(self, name: str, serial: str, width: int = 640, height: int = 480, fps: int = 30):
        self.name, self.serial = name, serial
        self.width, self.height, self.fps = width, height, fps
        self.counters = CameraCounters()
        self._latest: CameraFrame | None = None
        self._last_number: int | None = None
        self._cond = threading.Condition()
        self._sensor = None

    def start(self, device) -> RealSenseCamera:
        rs = _rs()
        sensor = self._color_sensor(device)
        profile = None
        for p in sensor.get_stream_profiles():
            if p.stream_type() != rs.stream.color or p.format() != rs.format.rgb8 or p.fps() != self.fps:
                continue
            v = p.as_video_stream_profile()
            if (v.width(), v.height()) == (self.width, self.height):
                profile = p
                break
        if profile is None:
            raise DeviceError(
                f"camera {self.name!r} ({self.serial}) has no colour stream {self.width}x{self.height} rgb8 "
                f"at {self.fps} fps"
            )
        sensor.open(profile)
        sensor.start(self._on_frame)
        self._sensor = sensor
        return self

    def _color_sensor(self, device):
        rs = _rs()
        for s in device.query_sensors():
            if any(p.stream_type() == rs.stream.color for p in s.get_stream_profiles()):
                return s
        raise DeviceError(f"RealSense {self.serial!r} has no colour sensor")

    def _on_frame(self, frame) -> None:
        t_ns = time.monotonic_ns()
        vf = frame.as_video_frame()
        img = np.asanyarray(vf.get_data())
        if img.shape != (self.height, self.width, 3):
            self.counters.bad_frames += 1
            return
        n = int(frame.get_frame_number())
        with self._cond:
            if self._last_number is not None and n > self._last_number + 1:
                self.counters.dropped += n - self._last_number - 1
            self._last_number = n
            self.counters.frames += 1
            domain = str(frame.get_frame_timestamp_domain()).rsplit(".", 1)[-1]
            self._latest = CameraFrame(img.copy(), t_ns, float(frame.get_timestamp()), domain, n)
            self._cond.notify_all()

    def latest(self) -> CameraFrame | None:
        with self._cond:
            return self._latest

    def wait_for_frame(self, after_number: int | None = None, timeout_s: float = 1.0) -> CameraFrame:
        """Block until a frame newer than ``after_number`` arrives."""
        with self._cond:
            ok = self._cond.wait_for(
                lambda: (
                    self._latest is not None
                    and (after_number is None or self._latest.frame_number > after_number)
                ),
                timeout_s,
            )
            if not ok:
                raise DeviceTimeoutError(f"camera {self.name!r} ({self.serial}): no frame in {timeout_s} s")
            return self._latest  # type: ignore[return-value]

    def stop(self) -> None:
        if self._sensor is not None:
            self._sensor.stop()
            self._sensor.close()
            self._sensor = None


class RealSenseCameras:
    """The rig's cameras: name -> serial, opened together, read latest-value (never blocking the loop)."""

    def __init__(
        self,
        serials: dict[str, str],
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        find: Callable[[str], object] = find_device,
        stale_after_s: float = 0.5,
    ):
        if len(set(serials.values())) != len(serials):
            raise ConfigError(f"each camera needs its own serial number, got {serials}")
        if not stale_after_s > 0:
            raise ConfigError(f"stale_after_s must be > 0, got {stale_after_s}")
        self.cameras = {n: RealSenseCamera(n, s, width, height, fps) for n, s in serials.items()}
        self._find = find
        self.stale_after_s = stale_after_s

    def start(self) -> RealSenseCameras:
        started = []
        try:
            for cam in self.cameras.values():
                cam.start(self._find(cam.serial))
                started.append(cam)
        except BaseException:
            for cam in started:
                cam.stop()
            raise
        return self

    def frames(self) -> dict[str, CameraFrame | None]:
        """Each camera's newest frame (None before its first). Raises :class:`DeviceTimeoutError` when a
        camera that has delivered frames stopped: its newest is older than ``stale_after_s``."""
        now = time.monotonic_ns()
        out, stale = {}, []
        for n, c in self.cameras.items():
            fr = c.latest()
            if fr is not None and now - fr.t_ns > self.stale_after_s * 1e9:
                c.counters.stale += 1
                stale.append(
                    f"{n} ({c.serial}): newest frame #{fr.frame_number} is {(now - fr.t_ns) / 1e9:.2f} s old"
                )
            out[n] = fr
        if stale:
            raise DeviceTimeoutError(
                f"camera stopped delivering frames: {'; '.join(stale)} (check its USB link)"
            )
        return out

    def counters(self) -> dict[str, CameraCounters]:
        return {n: c.counters for n, c in self.cameras.items()}

    def stop(self) -> None:
        for cam in self.cameras.values():
            cam.stop()
