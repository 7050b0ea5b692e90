"""Deserialized ROS messages (rosbags objects, ROS 1 or ROS 2 field names) to the project's records."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import vilam_viz.recording.images as images
from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.recording.config import JoyMapping
from vilam_viz.recording.frame import LazyImage
from vilam_viz.types import LaserScan2D, Pose2D, Twist2D


def header_stamp_ns(msg: Any) -> int | None:
    """Header stamp in ns (ROS 1 `secs/nsecs` arrive as `sec/nanosec` in rosbags), None if no header."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    st = header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def yaw_of(q: Any) -> float:
    """The yaw (rad) of a quaternion message."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odometry(msg: Any) -> tuple[Pose2D, Twist2D]:
    """An Odometry message's planar pose and twist."""
    p = msg.pose.pose
    tw = msg.twist.twist
    return (
        Pose2D(float(p.position.x), float(p.position.y), yaw_of(p.orientation)),
        Twist2D(float(tw.linear.x), float(tw.angular.z)),
    )


def command(msg: Any, msgtype: str, joy: JoyMapping) -> Twist2D | None:
    """Twist / TwistStamped as (v, ω); Joy through the configured axis mapping (None if too few axes)."""
    if msgtype.endswith("TwistStamped"):
        msg = msg.twist
    elif msgtype.endswith("Joy"):
        axes = np.asarray(msg.axes)
        if len(axes) <= max(joy.v_axis, joy.w_axis):
            return None
        if joy.deadman_button is not None:
            buttons = np.asarray(msg.buttons)
            if len(buttons) <= joy.deadman_button or not buttons[joy.deadman_button]:
                return Twist2D(0.0, 0.0)
        return Twist2D(float(joy.v_scale * axes[joy.v_axis]), float(joy.w_scale * axes[joy.w_axis]))
    return Twist2D(float(msg.linear.x), float(msg.angular.z))


def scan(msg: Any, stamp_ns: int) -> LaserScan2D:
    """A LaserScan message as a `LaserScan2D` stamped `stamp_ns`."""
    return LaserScan2D(
        stamp_ns=stamp_ns,
        ranges=np.array(msg.ranges, dtype=np.float32),
        angle_min=float(msg.angle_min),
        angle_increment=float(msg.angle_increment),
        range_min=float(msg.range_min),
        range_max=float(msg.range_max),
    )


def pose_stamped(msg: Any) -> Pose2D:
    """A PoseStamped message's planar pose."""
    p = msg.pose
    return Pose2D(float(p.position.x), float(p.position.y), yaw_of(p.orientation))


def camera_info(msg: Any, mount: CameraConfig) -> CameraModel | None:
    """Intrinsics from CameraInfo (`K` in ROS 1, `k` in ROS 2) with the configured mount; None if unset."""
    K = getattr(msg, "K", None)
    if K is None:
        K = msg.k
    K = np.asarray(K, dtype=np.float64)
    if K.size != 9 or K[0] <= 0 or K[4] <= 0 or msg.width == 0 or msg.height == 0:
        return None  # an uncalibrated camera publishes zeros
    model = CameraModel.from_intrinsics(int(msg.width), int(msg.height), K, mount)
    D = getattr(msg, "D", None)
    D = msg.d if D is None else D
    return CameraModel(model.width, model.height, model.K, model.R, model.t, np.asarray(D, float))


def compressed_image(msg: Any, origin: str = "") -> LazyImage:
    """CompressedImage to a LazyImage holding its bytes (kind from the magic bytes, then `format`)."""
    data = msg.data.tobytes() if hasattr(msg.data, "tobytes") else bytes(msg.data)
    kind, offset = images.compressed_kind(str(msg.format), data, origin)
    return LazyImage(encoded=data, format=kind, origin=origin, offset=offset)


def raw_image(msg: Any, origin: str = "") -> LazyImage:
    """sensor_msgs/Image to RGB uint8 now (vectorised); failures name `origin`."""
    return LazyImage.from_rgb(images.raw_to_rgb(msg, origin))
