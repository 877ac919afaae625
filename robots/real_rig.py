"""``RealRig``: the lab's UR5 arms, SharpaWave hands and RealSense cameras behind the
:class:`~robots.rig.Rig` interface, configured by a YAML rig file (:mod:`robots.rig_file`).

The control model is the simulated rig's: ``command`` sets 56 targets per control period (clamped to
the joint limits and rate-limited, as in ``SimRig``), ``step`` waits out the period on the host clock.
The arms' servo threads interpolate those targets at the controller's rate and run their own deadman;
the hands take position targets at the control rate. Safety actions are explicit: :meth:`RealRig.hold`
freezes every joint where it is (the operator link calls it when heartbeats stop), :meth:`RealRig.stop`
decelerates and latches until :meth:`RealRig.rearm`. ``reset`` never moves the robot: it adopts the
measured pose as the target, because an unattended move to a home pose is not safe on hardware.

Device libraries are reached through :class:`RigBackends` (by default the real ones, imported lazily);
tests replace them at the libraries' documented Python API boundary.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robots.can_hand import CanHand, JointMotor
from robots.can_mit import MitMotor
from robots.errors import ClosedError, ConfigError, DeviceError, SafetyStopError
from robots.hand_driver import HandDriver
from robots.hardware_import import import_hardware
from robots.layout import ARM_SLICES, DIM, HAND_SLICES, JOINT_NAMES, joint_limits
from robots.realsense_cameras import RealSenseCameras, find_device
from robots.rig import CommandFilter, CommandReport, Observation, Rig
from robots.rig_description import RigDescription
from robots.rig_file import HandEntry, RigFile, load_rig_file
from robots.rotations import transform_to_pose
from robots.sharpa_hand import SharpaSdkHand
from robots.sharpa_wave import SIDES, fingertip_links, root_link
from robots.ur_rtde_arm import RtdeFactory, UrArm, connect_rtde


def open_can_bus(entry: HandEntry):
    """A python-can bus for a CAN hand."""
    can = import_hardware("can", "CAN hands (python-can)")
    try:
        return can.Bus(interface=entry.interface, channel=entry.channel, bitrate=entry.bitrate)
    except (can.CanError, OSError, ValueError) as exc:
        raise DeviceError(f"cannot open CAN channel {entry.channel!r} ({entry.interface}): {exc}") from exc


@dataclass
class RigBackends:
    """How the rig reaches its devices; each default imports the real library on first use."""

    rtde: RtdeFactory = connect_rtde  # (ip, servo Hz) -> (RTDEControlInterface, RTDEReceiveInterface)
    can_bus: Callable[[HandEntry], object] = open_can_bus  # hand entry -> python-can bus
    sharpa_sdk: object | None = None  # the SDK module; None = import the rig file's sdk_module
    realsense: Callable[[str], object] = find_device  # serial -> pyrealsense2 device


@dataclass
class RealObservation(Observation):
    """An observation with the devices' own clocks kept beside the host's."""

    image_device_t_ms: dict[str, float] = field(default_factory=dict)  # camera -> device time stamp, ms
    image_device_t_domain: dict[str, str] = field(default_factory=dict)  # camera -> its clock's domain
    arm_controller_t_s: dict[str, float] = field(default_factory=dict)  # side -> UR controller time, s
    image_frame_number: dict[str, int] = field(default_factory=dict)  # camera -> its frame counter


def make_hand(side: str, entry: HandEntry, backends: RigBackends) -> HandDriver:
    if entry.driver == "sharpa_sdk":
        return SharpaSdkHand(side, entry.serial, entry.sdk_module, sdk=backends.sharpa_sdk)
    signs = entry.signs or (1.0,) * 22
    offsets = entry.offsets or (0.0,) * 22
    joints = [
        JointMotor(MitMotor(i, entry.ranges, entry.kp, entry.kd), float(s), float(o))
        for i, s, o in zip(entry.motor_ids, signs, offsets, strict=True)
    ]
    return CanHand(side, backends.can_bus(entry), joints, entry.reply_timeout_s, entry.reply_id)


class RealRig(Rig):
    """The real bimanual rig. Sides or cameras absent from the rig file are simply not driven."""

    records_device_clocks = True

    def __init__(
        self, rig_file: RigFile, backends: RigBackends | None = None, hand_command_hz: float = 100.0
    ):
        if not hand_command_hz > 0:
            raise ConfigError(f"hand_command_hz must be > 0, got {hand_command_hz}")
        self.rig_file = rig_file
        # hand targets go out at most this often: a CAN hand carries each as 22 frames plus 22 replies,
        # so 100 Hz uses about half of a 1 Mbit/s bus (the arms' servo threads take any rate)
        self.hand_period_s = 1.0 / hand_command_hz
        self._hands_sent_s = -np.inf
        self._hands_pending = False
        self.backends = backends or RigBackends()
        self.fps = rig_file.fps
        self.description = RigDescription()
        self.limits = joint_limits()
        self.filter = CommandFilter(self.limits, self.period, rig_file.velocity_scale)
        self.arms = {
            s: UrArm(s, a.ip, a.servo, self.period, self.backends.rtde, self.description)
            for s, a in rig_file.arms.items()
        }
        self.hands = {s: make_hand(s, h, self.backends) for s, h in rig_file.hands.items()}
        cam = rig_file.cameras
        self.cameras = (
            RealSenseCameras(cam.serials, cam.width, cam.height, cam.fps, self.backends.realsense)
            if cam
            else None
        )
        self.camera_names = tuple(cam.serials) if cam else ()
        self._trees = {s: self.description.arm_hand_tree(s) for s in SIDES}
        self._target = np.zeros(DIM)
        self._next_tick: float | None = None
        self.late_steps = 0  # control periods that ended after their deadline
        self._holds: dict[str, str] = {}  # who holds (session, link, evaluator) -> why
        # every exchange with a device goes through this lock: commands come from the loop or the
        # sample-driven retarget thread, holds and stops from the link's thread, and a CAN hand's
        # request/reply pairs must not interleave on its bus
        self._io = threading.RLock()
        self.stopped_reason: str | None = None
        self._started: list = []
        self._closed = False
        self._start()

    def _start(self) -> None:
        try:
            for arm in self.arms.values():
                self._started.append(arm.start())
            for hand in self.hands.values():
                self._started.append(hand.start())
            if self.cameras is not None:
                self._started.append(self.cameras.start())
        except BaseException:
            self.close()
            raise
        self._target = self._measured_q()
        self._period_target = self._target.copy()
        # opened, nothing commands it yet (a session still sets up): held, not left to the deadman
        self.hold("opened; waiting for a session to start")

    # --- Rig interface ---------------------------------------------------------------------------
    def drain_servo_samples(self) -> dict[str, list[tuple[int, float, np.ndarray]]]:
        return {side: arm.drain_samples() for side, arm in self.arms.items()}

    def describe(self) -> dict:
        """The rig file (path and text, so an episode says exactly how it was recorded), each device's
        identity and controller, and the control rate. No task tracker: the operator judges success."""
        rf = self.rig_file
        try:
            text = rf.path.read_text()
        except OSError as exc:  # the file was read at start; say so rather than fail the episode
            text = f"(unreadable now: {exc})"
        hands = {}
        for side, h in rf.hands.items():
            hands[side] = (
                {"driver": h.driver, "serial": h.serial, "sdk_module": h.sdk_module}
                if h.driver == "sharpa_sdk"
                else {"driver": h.driver, "interface": h.interface, "channel": h.channel,
                      "bitrate": h.bitrate, "motor_ids": list(h.motor_ids)}
            )  # fmt: skip
        return {
            "kind": "real",
            "rig_file": str(rf.path.resolve()),
            "rig_file_text": text,
            "fps": self.fps,
            "velocity_scale": rf.velocity_scale,
            "arms": {
                s: {"ip": a.ip, "controller": a.servo.controller, "servo_hz": a.servo.servo_hz}
                for s, a in rf.arms.items()
            },
            "hands": hands,
            "cameras": (
                {
                    "serials": dict(rf.cameras.serials),
                    "width": rf.cameras.width,
                    "height": rf.cameras.height,
                    "fps": rf.cameras.fps,
                }
                if rf.cameras
                else {}
            ),
            "task_tracker": None,
        }

    def reset(self, seed: int | None = None) -> Observation:
        """Adopt the measured pose as the target (no motion); return the first observation."""
        with self._io:
            self._check_open()
            self._target = self._measured_q()
            self._period_target = self._target.copy()
            self._next_tick = None
            return self.observe()

    def command(self, targets: np.ndarray) -> CommandReport:
        with self._io:
            self._check_open()
            if self.stopped_reason is not None:
                raise SafetyStopError(f"the rig is stopped: {self.stopped_reason}; rearm() after clearing it")
            # relative to the target at the last step: commands within one period (sample-driven
            # retargeting) together move at most one period's worth
            report = self.filter.apply(targets, self._period_target)
            if self.holding_reason is not None:  # the target stays; the request is reported unapplied
                return CommandReport(self._target.copy(), report.clamped, report.rate_limited)
            self._target = report.target
            for side, arm in self.arms.items():
                arm.set_target(self._target[ARM_SLICES[side]])
            self._hands_pending = True
            if time.monotonic() - self._hands_sent_s >= self.hand_period_s:
                self._send_hands()
            return report

    def _send_hands(self) -> None:
        for side, hand in self.hands.items():
            hand.command(self._target[HAND_SLICES[side]])
        self._hands_sent_s, self._hands_pending = time.monotonic(), False

    def step(self) -> None:
        with self._io:  # not while waiting: other threads may hold or stop the rig meanwhile
            self._check_open()
            if self._hands_pending:  # the newest hand target, held back by the rate cap, goes out now
                self._send_hands()
            self._period_target = self._target.copy()
        now = time.monotonic()
        if self._next_tick is None:
            self._next_tick = now
        self._next_tick += self.period
        wait = self._next_tick - now
        if wait > 0:
            time.sleep(wait)
        else:
            self.late_steps += 1
            self._next_tick = now  # resynchronize instead of bursting to catch up

    def observe(self) -> RealObservation:
        with self._io:
            self._check_open()
            t_ns = time.monotonic_ns()
            q, qd = np.zeros(DIM), np.zeros(DIM)
            controller_t = {}
            for side, arm in self.arms.items():
                q[ARM_SLICES[side]], qd[ARM_SLICES[side]], controller_t[side] = arm.read()
            for side, hand in self.hands.items():
                q[HAND_SLICES[side]], qd[HAND_SLICES[side]] = hand.read()
            poses, tips = {}, {}
            for side in SIDES:
                T = self._trees[side].forward_kinematics(
                    {n: float(v) for n, v in zip(JOINT_NAMES, q, strict=True) if n.startswith(side)}
                )  # T_armbase_link
                T_armbase_wrist = T[root_link(side)]
                poses[side] = transform_to_pose(self.description.T_base_armbase(side) @ T_armbase_wrist)
                R_w, p_w = T_armbase_wrist[:3, :3], T_armbase_wrist[:3, 3]
                p_tips = np.array([T[f][:3, 3] for f in fingertip_links(side)])
                tips[side] = (p_tips - p_w) @ R_w  # R_w^T (p - p_w), row-wise
            images, image_t, dev_t, dev_dom, numbers = {}, {}, {}, {}, {}
            if self.cameras is not None:
                for name, fr in self.cameras.frames().items():
                    if fr is None:
                        continue  # no frame yet: absent, not a made-up image
                    images[name], image_t[name] = fr.image, fr.t_ns
                    dev_t[name], dev_dom[name] = fr.device_t_ms, fr.device_t_domain
                    numbers[name] = fr.frame_number
            return RealObservation(
                t_ns=t_ns, q=q, qd=qd, images=images, image_t_ns=image_t, pose_base_wrist=poses,
                p_wrist_fingertips=tips, sim_time=None, target=self._target.copy(), image_device_t_ms=dev_t,
                image_device_t_domain=dev_dom, arm_controller_t_s=controller_t, image_frame_number=numbers,
            )  # fmt: skip

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for dev in reversed(self._started):
            try:
                (dev.stop if isinstance(dev, RealSenseCameras) else dev.close)()
            except Exception:  # closing the rest matters more than one device's complaint
                pass
        self._started.clear()

    # --- safety ------------------------------------------------------------------------------------
    @property
    def holding_reason(self) -> str | None:
        """Why the rig holds (the first of its holders' reasons), or None."""
        return next(iter(self._holds.values()), None)

    def hold(self, reason: str, by: str = "session") -> None:
        """Freeze every joint at its current target; later commands are reported but not applied.

        Holds are counted per holder (``by``: the session between episodes, the link's watchdog, the
        evaluator while the operator judges): the rig moves again only when every holder has resumed,
        so a link that comes back cannot release a hold the session still needs. A held arm's
        deadman is suspended (it holds by design, not because its caller died)."""
        with self._io:
            self._holds.setdefault(by, reason)
            for arm in self.arms.values():
                arm.hold(reason)
            for side, hand in self.hands.items():
                hand.command(self._target[HAND_SLICES[side]])

    def resume(self, by: str = "session") -> None:
        """Leave ``by``'s hold; when no other holder remains the next command continues from the current
        target (rate-limited, no jump)."""
        with self._io:
            self._holds.pop(by, None)
            if self._holds:
                return
            for side, arm in self.arms.items():
                arm.resume()
                self._target[ARM_SLICES[side]] = arm.q_sent
            self._period_target = self._target.copy()

    def stop(self, reason: str) -> None:
        """Decelerate the arms and latch; the hands hold their positions."""
        with self._io:
            if self.stopped_reason is None:
                self.stopped_reason = reason
            for arm in self.arms.values():
                arm.stop(reason)

    def rearm(self) -> None:
        with self._io:
            for arm in self.arms.values():
                arm.rearm()
            self.stopped_reason = None
            self._holds.clear()
            self._target = self._measured_q()

    def status(self) -> dict:
        """Counters of every device: for the progress line, the doctor and the episode attributes."""
        out = {"late_steps": self.late_steps, "filter": dict(self.filter.counts),
               "holding": self.holding_reason, "stopped": self.stopped_reason}  # fmt: skip
        for side, arm in self.arms.items():
            out[f"{side}_arm"] = vars(arm.counters) | {"stopped": arm.stopped_reason, "holding": arm.holding}
        for side, hand in self.hands.items():
            out[f"{side}_hand"] = {"faults": [vars(f) for f in hand.faults()]}
        if self.cameras is not None:
            out["cameras"] = {n: vars(c) for n, c in self.cameras.counters().items()}
        return out

    # --- internals ---------------------------------------------------------------------------------
    def _measured_q(self) -> np.ndarray:
        """The measured pose; joints not driven by this rig file read as the target they already had."""
        with self._io:
            q = self._target.copy()
            for side, arm in self.arms.items():
                q[ARM_SLICES[side]] = arm.read()[0]
            for side, hand in self.hands.items():
                q[HAND_SLICES[side]] = hand.read()[0]
            return self.limits.clip(q)

    def _check_open(self) -> None:
        if self._closed:
            raise ClosedError("RealRig is closed")


def open_rig(rig_file_path: str | Path, backends: RigBackends | None = None) -> RealRig:
    """Read a rig file and connect every device it names; the caller closes the rig (or uses ``with``)."""
    return RealRig(load_rig_file(rig_file_path), backends)
