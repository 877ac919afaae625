# An example rig file for `lima-teleop record --rig real RIGFILE`, `lima eval --rig real` and
# `lima-teleop doctor RIGFILE`. Format: docs/rig_file.md. Addresses and serials are placeholders.
fps: 30                      # control / recording rate, Hz
velocity_scale: 0.5          # per-step rate limit, fraction of the rated joint velocities

arms:
  left:
    ip: 192.168.1.10         # UR controller (RTDE, port 30004)
    controller: e-series     # e-series: 500 Hz servo; cb3: 125 Hz
    lookahead_time: 0.1      # servoJ lookahead, s (0.03..0.2)
    gain: 300                # servoJ gain (100..2000)
    max_joint_velocity: 1.0  # software joint-speed limit, rad/s
    hold_after_s: 0.1        # deadman: hold when the latest target is older than this
    stop_after_s: 0.5        # deadman: servoStop when older than this
    workspace_min: [-0.4, -0.9, 0.0]   # wrist-flange box in the rig base frame, m
    workspace_max: [1.0, 0.9, 1.2]
  right:
    ip: 192.168.1.11
    controller: e-series

hands:
  left:
    driver: sharpa_sdk       # the vendor SDK (docs/rig_file.md: the boundary it must provide)
    serial: SW-L-000123
    sdk_module: sharpa_wave_sdk
  right:
    driver: can              # MIT-mode CAN actuators, one per joint, in SharpaWave controller order
    channel: can0
    interface: socketcan
    bitrate: 1000000
    motor_ids: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22]
    ranges: {p_max: 12.5, v_max: 65.0, kp_max: 500.0, kd_max: 5.0, t_max: 18.0}
    kp: 5.0
    kd: 0.2
    reply_timeout_s: 0.005

cameras:
  serials:                   # RealSense D435 serial numbers per view
    head: "123456789012"
    left_wrist: "123456789013"
    right_wrist: "123456789014"
  width: 640
  height: 480
  fps: 30

link:                        # the operator station (MAVLink 2, signed)
  host: 127.0.0.1            # the address the rig host listens on: its own LAN address in a lab (where the operator PC sends)
  port: 14600
  key_file: operator_link.key   # 32-byte key shared with the operator PC (lima-teleop link-keygen)
  hold_after_s: 0.3          # no heartbeat for this long: the rig holds
  stop_after_s: 1.0          # ... for this long: the rig stops until re-armed
