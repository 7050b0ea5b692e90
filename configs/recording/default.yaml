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
  # Without a LaserScan, the 2D scan is derived from a 3D LiDAR's PointCloud2 (/velodyne_points,
  # /ouster/points) the way ROS's pointcloud_to_laserscan does; inspect's inputs say so.
  cloud_scan:
    enabled: true
    target_frame: base_link     # points moved into this frame by /tf_static or /tf, else `mount`
    min_height: 0.1             # height band kept, m above target_frame
    max_height: 1.5
    angle_min: -3.141592653589793
    angle_max: 3.141592653589793
    angle_increment: 0.017453292519943295   # 1 degree: 360 beams
    range_min: 0.3              # nearer points (the robot's own body) left out, m
    range_max: 30.0
    use_inf: true               # a beam without a point: inf (else range_max + inf_epsilon)
    inf_epsilon: 1.0
    use_tf: true
    mount: [0.0, 0.0, 0.6, 0.0, 0.0, 0.0]   # x y z roll pitch yaw of the LiDAR when tf has none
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
