"""Topic roles and the default names the writer uses (Husky ROS 1 + RealSense) — shared by reader and writer."""

from __future__ import annotations

from typing import Final, Literal

from vilam_viz.groundtruth import GROUND_TRUTH_MSGTYPE, GROUND_TRUTH_TOPIC

Role = Literal["image", "camera_info", "odometry", "command", "scan", "imu", "goal", "ground_truth"]
ROLES: Final[tuple[Role, ...]] = (
    "image",
    "camera_info",
    "odometry",
    "command",
    "scan",
    "imu",
    "goal",
    "ground_truth",
)

# What the writer produces by default: a Clearpath Husky (ROS 1) with a RealSense D435i.
DEFAULT_TOPICS: Final[dict[Role, str]] = {
    "image": "/camera/color/image_raw/compressed",
    "camera_info": "/camera/color/camera_info",
    "odometry": "/husky_velocity_controller/odom",
    "command": "/joy_teleop/cmd_vel",
    "scan": "/front/scan",
    "imu": "/imu/data",
    "goal": "/move_base_simple/goal",
    "ground_truth": GROUND_TRUTH_TOPIC,
}

# Message types (ROS 2 style names, which rosbags uses for ROS 1 bags too).
COMPRESSED_IMAGE: Final = "sensor_msgs/msg/CompressedImage"
IMAGE: Final = "sensor_msgs/msg/Image"
CAMERA_INFO: Final = "sensor_msgs/msg/CameraInfo"
ODOMETRY: Final = "nav_msgs/msg/Odometry"
TWIST: Final = "geometry_msgs/msg/Twist"
TWIST_STAMPED: Final = "geometry_msgs/msg/TwistStamped"
JOY: Final = "sensor_msgs/msg/Joy"
LASER_SCAN: Final = "sensor_msgs/msg/LaserScan"
POINT_CLOUD2: Final = "sensor_msgs/msg/PointCloud2"  # a 3D LiDAR: the scan is derived from it
TF_TYPES: Final = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
IMU: Final = "sensor_msgs/msg/Imu"
POSE_STAMPED: Final = "geometry_msgs/msg/PoseStamped"
STRING: Final = GROUND_TRUTH_MSGTYPE

# Which message types can fill each role (first is what the writer uses).
ROLE_TYPES: Final[dict[Role, tuple[str, ...]]] = {
    "image": (COMPRESSED_IMAGE, IMAGE),
    "camera_info": (CAMERA_INFO,),
    "odometry": (ODOMETRY,),
    "command": (TWIST, TWIST_STAMPED, JOY),
    "scan": (LASER_SCAN, POINT_CLOUD2),
    "imu": (IMU,),
    "goal": (POSE_STAMPED,),
    "ground_truth": (STRING,),
}


def normalize_msgtype(msgtype: str) -> str:
    """`sensor_msgs/Image` (old rosbag2 / ROS 1 spelling) -> `sensor_msgs/msg/Image`."""
    parts = msgtype.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype
