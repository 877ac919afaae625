"""The YAML rig file: where the real rig's devices are (IP addresses, serial numbers, CAN channels, camera
assignment) and how they are driven. Format: ``docs/rig_file.md``; example: ``docs/example_rig.yaml``.

Every section is checked on load; an unknown key (a typo) or a bad value raises ``ValueError`` naming
the key path, so a mistake is found at the desk and not when the arm moves.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from robots.errors import ConfigError
from robots.mit_protocol import MitRanges
from robots.sharpa_wave import SIDES
from robots.ur_rtde_arm import UrServoConfig

CAMERA_NAMES = ("head", "left_wrist", "right_wrist")


@dataclass(frozen=True)
class ArmEntry:
    ip: str  # the UR controller's address
    servo: UrServoConfig  # servo rate, lookahead, gain, limits, deadman, workspace box


@dataclass(frozen=True)
class HandEntry:
    driver: str  # "sharpa_sdk" or "can"
    serial: str = ""  # sharpa_sdk: the hand's serial number
    sdk_module: str = "sharpa_wave_sdk"  # sharpa_sdk: the SDK (or adapter) module to import
    channel: str = ""  # can: the python-can channel (can0, PCAN_USBBUS1, ...)
    interface: str = "socketcan"  # can: the python-can interface
    bitrate: int = 1_000_000  # can: bit rate, bit/s
    motor_ids: tuple[int, ...] = ()  # can: 22 CAN ids in SharpaWave controller order
    signs: tuple[float, ...] = ()  # can: 22 motor directions (+1/-1); empty = all +1
    offsets: tuple[float, ...] = ()  # can: 22 joint positions at motor zero, rad; empty = all 0
    ranges: MitRanges = field(default_factory=MitRanges)  # can: the firmware's MIT value ranges
    kp: float = 5.0  # can: position gain, N m/rad
    kd: float = 0.2  # can: velocity gain, N m s/rad
    reply_timeout_s: float = 0.005  # can: how long to wait for each reply
    reply_id: int = 0  # can: the arbitration id the motors answer on (the MIT firmware's master id)

    def __post_init__(self) -> None:
        if self.driver not in ("sharpa_sdk", "can"):
            raise ConfigError(f"hand driver must be 'sharpa_sdk' or 'can', got {self.driver!r}")
        if self.driver == "sharpa_sdk" and not self.serial:
            raise ConfigError("a sharpa_sdk hand needs its serial")
        if self.driver == "can":
            if not self.channel:
                raise ConfigError("a can hand needs its channel")
            if len(self.motor_ids) != 22 or len(set(self.motor_ids)) != 22:
                raise ConfigError(f"a can hand needs 22 distinct motor_ids, got {list(self.motor_ids)}")
            bad = [i for i in self.motor_ids if not 1 <= int(i) <= 255]
            if bad:
                raise ConfigError(
                    f"can hand motor_ids {bad} are outside 1..255: an MIT reply names its motor in one byte"
                )
            if not 0 <= self.reply_id < 0x800 or self.reply_id in self.motor_ids:
                raise ConfigError(
                    f"can hand reply_id {self.reply_id} must be an 11-bit id no motor has (the master id)"
                )
            for name in ("signs", "offsets"):
                if len(getattr(self, name)) not in (0, 22):
                    raise ConfigError(
                        f"hand {name} must list 22 values (or none), got {len(getattr(self, name))}"
                    )


@dataclass(frozen=True)
class CameraEntry:
    serials: dict[str, str]  # camera name (head, left_wrist, right_wrist) -> RealSense serial number
    width: int = 640  # colour stream width, px
    height: int = 480  # colour stream height, px
    fps: int = 30  # colour stream rate, Hz

    def __post_init__(self) -> None:
        unknown = set(self.serials) - set(CAMERA_NAMES)
        if unknown:
            raise ConfigError(
                f"unknown camera names {sorted(unknown)}; the rig's cameras are {list(CAMERA_NAMES)}"
            )
        if len(set(self.serials.values())) != len(self.serials):
            raise ConfigError(f"cameras must have distinct serials, got {self.serials}")


@dataclass(frozen=True)
class LinkEntry:
    host: str = "127.0.0.1"  # address the rig host listens on for the operator station
    port: int = 14600  # UDP port
    key_file: str = ""  # the shared 32-byte signing key (relative to the rig file)
    hold_after_s: float = 0.3  # no valid heartbeat for this long: the rig holds
    stop_after_s: float = 1.0  # ... for this long: the rig stops

    def __post_init__(self) -> None:
        if not 0 < self.port < 65536:
            raise ConfigError(f"link port must be in 1..65535, got {self.port}")
        if not 0 < self.hold_after_s < self.stop_after_s:
            raise ConfigError(
                f"link needs 0 < hold_after_s < stop_after_s, got {self.hold_after_s}, {self.stop_after_s}"
            )


@dataclass(frozen=True)
class RigFile:
    path: Path  # where it was read from (relative paths inside resolve against its folder)
    fps: float  # control rate, Hz
    velocity_scale: float  # per-step rate limit as a fraction of the rated joint velocities
    arms: dict[str, ArmEntry]
    hands: dict[str, HandEntry]
    cameras: CameraEntry | None
    link: LinkEntry | None

    def resolve(self, p: str) -> Path:
        q = Path(p).expanduser()
        return q if q.is_absolute() else self.path.parent / q


def _take(d: dict, allowed: set[str], where: str) -> dict:
    if not isinstance(d, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(d).__name__}")
    unknown = set(d) - allowed
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}")
    return d


def _fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _build(cls, d: dict, where: str, **conv):
    try:
        return cls(**{k: conv[k](v) if k in conv else v for k, v in d.items()})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def load_rig_file(path: str | Path) -> RigFile:
    """Read and check a rig file."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"rig file {str(path)!r} does not exist")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"rig file {path}: not valid YAML: {exc}") from exc
    top = _take(raw or {}, {"fps", "velocity_scale", "arms", "hands", "cameras", "link"}, str(path))
    fps = float(top.get("fps", 30.0))
    if not 1 <= fps <= 200:
        raise ConfigError(f"{path}: fps must be in [1, 200] Hz, got {fps}")
    vscale = float(top.get("velocity_scale", 1.0))
    if not 0 < vscale <= 1:
        raise ConfigError(f"{path}: velocity_scale must be in (0, 1], got {vscale}")

    arms = {}
    for side, a in _take(top.get("arms") or {}, set(SIDES), "arms").items():
        a = _take(a, {"ip"} | _fields(UrServoConfig), f"arms.{side}")
        if not a.get("ip"):
            raise ConfigError(f"arms.{side}: needs ip")
        servo = {k: v for k, v in a.items() if k != "ip"}
        tup = {"workspace_min": tuple, "workspace_max": tuple}
        arms[side] = ArmEntry(str(a["ip"]), _build(UrServoConfig, servo, f"arms.{side}", **tup))

    hands = {}
    for side, h in _take(top.get("hands") or {}, set(SIDES), "hands").items():
        h = _take(h, _fields(HandEntry), f"hands.{side}")
        where = f"hands.{side}.ranges"
        conv = {
            "motor_ids": tuple, "signs": tuple, "offsets": tuple, "serial": str,
            "ranges": lambda r, w=where: _build(MitRanges, _take(r, _fields(MitRanges), w), w),
        }  # fmt: skip
        hands[side] = _build(HandEntry, h, f"hands.{side}", **conv)

    cameras = None
    if top.get("cameras") is not None:
        c = _take(top["cameras"], _fields(CameraEntry), "cameras")
        conv = {
            "serials": lambda s: {
                str(k): str(v) for k, v in _take(s, set(CAMERA_NAMES), "cameras.serials").items()
            }
        }
        cameras = _build(CameraEntry, c, "cameras", **conv)

    link = None
    if top.get("link") is not None:
        link = _build(LinkEntry, _take(top["link"], _fields(LinkEntry), "link"), "link")
    if not arms and not hands and cameras is None:
        raise ConfigError(f"{path}: the rig file names no arms, hands or cameras")
    return RigFile(path, fps, vscale, arms, hands, cameras, link)
