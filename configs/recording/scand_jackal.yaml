# SCAND Jackal runs (ROS 1): Kinect RGB, wheel odometry, Bluetooth joystick as the human command.
# The intrinsics are nominal Kinect v1 values and the mount is an estimate: SCAND's Jackal bags
# carry no CameraInfo for the RGB topic, so measure your own if projections matter.
# The same section for every command that reads bags: `--config` this file, or
# `--set recording=THIS.yaml`, or single keys with `--set recording.KEY=VALUE`.
recording:
  topics:
    image: /camera/rgb/image_raw/compressed
    odometry: /jackal_velocity_controller/odom
    command: /bluetooth_teleop/joy
  joy:
    v_axis: 4
    v_scale: -1.6
    w_axis: 0
    w_scale: -1.5707963267948966
  camera:
    width: 640
    height: 480
    fx: 525.0
    fy: 525.0
    cx: 319.5
    cy: 239.5
    x: 0.2
    y: 0.0
    z: 0.45
    pitch: 0.0
    yaw: 0.0
