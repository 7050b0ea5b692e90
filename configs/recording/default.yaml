# Reading a recording into Frames: Clearpath Husky + RealSense D435i defaults.
# Unset topics are detected from names and types (`vilam-viz inspect PATH` shows the choice and why).
# The same section for every command that reads bags: `--config` this file, or
# `--set recording=THIS.yaml`, or single keys with `--set recording.KEY=VALUE`.
recording:
  topics: {}
  disabled_roles: []
  required_roles: [image]
  # SCAND's joystick mapping (used only when the command topic is sensor_msgs/Joy).
  joy:
    v_axis: 4
    v_scale: -1.6
    w_axis: 0
    w_scale: -1.5707963267948966
    deadman_button: null
  command_stale_s: 0.5
  odom_max_gap_s: 0.5
  odom_nearest_s: 0.05
  scan_window_s: null        # null: one scan period (1 / the scan topic's rate)
  ground_truth_window_s: 0.05
  stamp_tolerance_s: 1.0
  reorder_slack_s: 0.25
  # Mount always comes from here; intrinsics only when the recording has no CameraInfo AND its
  # image has this size (else frames are refused: set this camera's intrinsics, or a camera YAML
  # with `camera: FILE.yaml`). CameraInfo calibrated at another size is rescaled to the image.
  require_camera: true
  camera:
    width: 640
    height: 480
    fx: 615.0
    fy: 615.0
    cx: 320.0
    cy: 240.0
    x: 0.35
    y: 0.0
    z: 0.6
    pitch: 0.15
    yaw: 0.0
