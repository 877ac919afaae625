"""The episode file format (HDF5, one file per episode), version 2. See docs/episode_format.md.

Names and shapes are defined here once; the writer, the reader, recovery and inspection all use them.
"""

from __future__ import annotations

from robots.errors import ConfigError

SCHEMA = "lima-episode"
SCHEMA_VERSION = 2
# Version 2: frame t pairs the observation measured at tick t with the command issued after it (observe,
# then act, as LeRobot records), so ``action[t:t+K]`` is what a policy that sees frame t must produce.
# Version 1 recorded command k, stepped, then observed: its frame k held the observation taken *after*
# command k, so the command issued after that observation is frame k+1's. Version-1 files are read with
# that shift applied (:func:`label_shift`); the files themselves are never rewritten.
READABLE_VERSIONS = (1, 2)


def label_shift(version: int) -> int:
    """How many frames later than its observation a file of ``version`` stores the command issued after
    it: 1 for version 1, 0 from version 2 on."""
    if version not in READABLE_VERSIONS:
        raise ConfigError(f"schema_version {version}; this toolkit reads {READABLE_VERSIONS}")
    return 1 if version == 1 else 0


PARTIAL_SUFFIX = ".h5.partial"  # a file still being written (or left by a crash)
FINAL_SUFFIX = ".h5"

# root attributes
STATUS_RECORDING, STATUS_COMPLETE, STATUS_RECOVERED = "recording", "complete", "recovered"
REQUIRED_ATTRS = (
    "schema",
    "schema_version",
    "status",
    "task",
    "instruction",
    "fps",
    "camera_names",
    "joint_names",
)

# per-frame datasets under /frames (N = number of frames); t_ns is written last for each frame, so its
# length is the number of frames fully on disk
FRAMES = "frames"
FRAME_DATASETS: dict[str, tuple[tuple[int, ...], str]] = {
    "state": ((56,), "f8"),  # measured joint positions, rad, 56-vector layout
    "action": ((56,), "f8"),  # commanded joint targets, rad
    "velocity": ((56,), "f8"),  # measured joint velocities, rad/s
    "pose_base_wrist": ((2, 7), "f8"),  # [left, right] wrist pose in the rig base frame: xyz, wxyz
    "p_wrist_fingertips": ((2, 5, 3), "f8"),  # [left, right] x [thumb..pinky] in the wrist frame, m
    "image_t_ns": ((3,), "i8"),  # capture time of each camera's image (camera_names order)
    "t_ns": ((), "i8"),  # control tick time, time.monotonic_ns() of the recording host
}
# per-frame datasets present only in some episodes, written before t_ns like the others:
# object_poses (N, K, 7): the task objects' poses (xyz, wxyz, world frame) where the rig knows them (the
# simulation); the root attribute object_names (JSON list) gives their order
OBJECT_POSES, OBJECT_NAMES = "object_poses", "object_names"
# First frame whose action is the demonstrator's (a correction recorded after a policy drove the rig:
# the frames before it hold the policy's own actions, which are not labels). Absent: 0.
LABELS_FROM_FRAME = "labels_from_frame"
# command_noise (N, 56): DART noise added to action[t] when it was sent (teleop.command_noise); the
# root attribute of the same name holds the noise's parameters (JSON). action[t] stays the
# demonstrator's clean command, the label; what the rig was sent is action[t] + command_noise[t]
COMMAND_NOISE = "command_noise"
# Device clocks, on hardware (root attribute device_clocks true): image_device_t_ms (N, C) each camera's
# own time stamp of the frame's image, ms, in the domain the root attribute image_device_t_domain (JSON
# list, camera_names order) names (hardware_clock, global_time, system_time); image_frame_number (N, C)
# its frame counter; arm_controller_t_s (N, 2) [left, right] the UR controller's clock, s, when the state
# was read. NaN / -1 where a device is absent.
IMAGE_DEVICE_T_MS, IMAGE_FRAME_NUMBER, ARM_CONTROLLER_T_S = (
    "image_device_t_ms", "image_frame_number", "arm_controller_t_s",
)  # fmt: skip
DEVICE_CLOCKS = "device_clocks"
OPTIONAL_FRAME_DATASETS = (
    OBJECT_POSES,
    COMMAND_NOISE,
    IMAGE_DEVICE_T_MS,
    IMAGE_FRAME_NUMBER,
    ARM_CONTROLLER_T_S,
)


def frame_dataset_names(frames_group) -> list[str]:
    """The per-frame datasets of an episode's /frames group, optional ones first and t_ns last."""
    return [n for n in OPTIONAL_FRAME_DATASETS if n in frames_group] + list(FRAME_DATASETS)


# /cameras/<name>/jpeg: (B,) uint8, the frames' JPEG files back to back; /cameras/<name>/end: (N,) int64,
# where each frame's bytes end (frame i = jpeg[end[i-1]:end[i]]). Fixed-type datasets, because HDF5's
# SWMR mode (crash safety) does not support variable-length types.
CAMERAS = "cameras"
OPERATOR = "operator"  # /operator/<stream>/{t_ns (M,), value (M, D), valid (M,)} at native rates
OPERATOR_STREAMS = {"wrist_left": 7, "wrist_right": 7, "glove_left": 20, "glove_right": 20, "clutch": 1}
RIG = "rig"  # /rig/servo_state/{t_ns, value (M, 56), valid}: joint state at the rig's servo rate
# /rig/servo_<side>/{t_ns, value (M, 7), valid}: each UR arm's servo ticks (hardware): value is the
# controller's clock (s, RTDE timestamp) then the 6 measured joint positions, t_ns the host's clock
SERVO_STREAMS = {"servo_left": 7, "servo_right": 7}
# every native-rate stream, by its group path
NATIVE_STREAMS = {
    **{f"{OPERATOR}/{k}": d for k, d in OPERATOR_STREAMS.items()},
    f"{RIG}/servo_state": 56,
    **{f"{RIG}/{k}": d for k, d in SERVO_STREAMS.items()},
}
