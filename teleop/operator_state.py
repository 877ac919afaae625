"""The latest sample of every operator input, shared between device threads and the teleop loop.

Device drivers (and the scripted and replay operators, which go through exactly the same path) write
into an :class:`OperatorState` at their native rates; the loop takes a snapshot whenever it needs one.
The lock is held only to copy a few small arrays, so the loop never waits on a device.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from retarget.operator_frame import SIDES, OperatorFrame
from robots.errors import ConfigError

SampleListener = Callable[[str, int, "np.ndarray | float | None", bool], None]


class OperatorState:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._frame = OperatorFrame(t_ns=0)
        self._device_t_ns: dict[str, int | None] = {
            f"{k}_{s}": None for k in ("wrist", "glove") for s in SIDES
        }
        self.samples = {f"{k}_{s}": 0 for k in ("wrist", "glove") for s in SIDES}  # received per stream
        self._listeners: list[SampleListener] = []
        self._arrival_ns = 0  # host clock when the newest sample was handed over (whatever its stamp)

    def add_listener(self, fn: SampleListener) -> None:
        """Call ``fn(stream, t_ns, value, valid)`` for every raw sample (e.g. a recorder); keep it quick."""
        self._listeners.append(fn)

    def remove_listener(self, fn: SampleListener) -> None:
        if fn in self._listeners:
            self._listeners.remove(fn)

    def _emit(self, stream: str, t_ns: int, value, valid: bool) -> None:
        for fn in list(self._listeners):
            fn(stream, t_ns, value, valid)

    def update_wrist(
        self,
        side: str,
        pose: np.ndarray | None,
        valid: bool,
        t_ns: int | None = None,
        device_t_ns: int | None = None,
    ) -> None:
        """A tracker sample: pose (7,) in tracking space (xyz, wxyz), received at host time ``t_ns``."""
        self._update("wrist", side, pose, valid, t_ns, device_t_ns)

    def update_glove(
        self,
        side: str,
        angles_rad: np.ndarray | None,
        valid: bool,
        t_ns: int | None = None,
        device_t_ns: int | None = None,
    ) -> None:
        """A glove sample: 20 ergonomics angles in radians."""
        self._update("glove", side, angles_rad, valid, t_ns, device_t_ns)

    def _update(
        self, kind: str, side: str, value, valid: bool, t_ns: int | None, device_t_ns: int | None
    ) -> None:
        self._check(side)
        t = time.monotonic_ns() if t_ns is None else t_ns
        arr = None if value is None else np.array(value, dtype=float)
        f = self._frame
        values, valids, stamps = (
            (f.wrist_pose, f.wrist_valid, f.wrist_t_ns)
            if kind == "wrist"
            else (f.glove, f.glove_valid, f.glove_t_ns)
        )
        stream = f"{kind}_{side}"
        with self._lock:
            values[side], valids[side], stamps[side] = arr, bool(valid), t
            self._device_t_ns[stream] = device_t_ns
            self.samples[stream] += 1
            self._arrival_ns = time.monotonic_ns()
        self._emit(stream, t, value, valid)

    def set_engaged(self, engaged: bool, t_ns: int | None = None) -> None:
        with self._lock:
            changed = self._frame.engaged != bool(engaged)
            self._frame.engaged = bool(engaged)
        if changed:
            self._emit("clutch", time.monotonic_ns() if t_ns is None else t_ns, float(engaged), True)

    def snapshot(self, t_ns: int | None = None) -> OperatorFrame:
        """A copy of the latest values, stamped ``t_ns`` (now by default)."""
        with self._lock:
            f = self._frame
            return OperatorFrame(
                t_ns=time.monotonic_ns() if t_ns is None else t_ns,
                wrist_pose={s: None if f.wrist_pose[s] is None else f.wrist_pose[s].copy() for s in SIDES},
                wrist_t_ns=dict(f.wrist_t_ns),
                wrist_valid=dict(f.wrist_valid),
                glove={s: None if f.glove[s] is None else f.glove[s].copy() for s in SIDES},
                glove_t_ns=dict(f.glove_t_ns),
                glove_valid=dict(f.glove_valid),
                engaged=f.engaged,
            )

    @property
    def newest_arrival_ns(self) -> int:
        """Host time (monotonic ns) at which the newest sample entered this state; 0 before any.

        A sample's own stamp may be earlier (a replayed stream stamps its schedule); latency from
        sample in to command out is measured from this moment."""
        with self._lock:
            return self._arrival_ns

    def device_times(self) -> dict[str, int | None]:
        with self._lock:
            return dict(self._device_t_ns)

    @staticmethod
    def _check(side: str) -> None:
        if side not in SIDES:
            raise ConfigError(f"side must be 'left' or 'right', got {side!r}")
