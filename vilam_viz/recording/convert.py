"""Deserialized ROS messages (rosbags objects, ROS 1 or ROS 2 field names) to the project's records."""

from __future__ import annotations

import math
from typing import Any, Literal

import cv2
import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.recording.config import JoyMapping
from vilam_viz.recording.frame import LazyImage
from vilam_viz.types import LaserScan2D, Pose2D, Twist2D

NOT_COLOUR_ENCODINGS = {"mono8", "mono16", "8uc1", "16uc1", "16sc1", "32fc1", "64fc1"}


def header_stamp_ns(msg: Any) -> int | None:
    """Header stamp in ns (ROS 1 `secs/nsecs` arrive as `sec/nanosec` in rosbags), None if no header."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    st = header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def yaw_of(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odometry(msg: Any) -> tuple[Pose2D, Twist2D]:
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
    return LaserScan2D(
        stamp_ns=stamp_ns,
        ranges=np.array(msg.ranges, dtype=np.float32),
        angle_min=float(msg.angle_min),
        angle_increment=float(msg.angle_increment),
        range_min=float(msg.range_min),
        range_max=float(msg.range_max),
    )


def pose_stamped(msg: Any) -> Pose2D:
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


def compressed_is_colour(fmt: str) -> tuple[bool, str]:
    """From `format` ("rgb8; jpeg compressed bgr8", "16UC1; compressedDepth png"): colour or not."""
    f = fmt.strip().lower()
    if "compresseddepth" in f:
        return False, fmt
    enc = f.split(";")[0].strip() if ";" in f else ""
    return enc not in NOT_COLOUR_ENCODINGS, fmt


def compressed_image(msg: Any, origin: str = "") -> LazyImage:
    fmt = str(msg.format).lower()
    kind: Literal["png", "jpeg"] = "png" if "png" in fmt else "jpeg"
    return LazyImage(encoded=msg.data.tobytes(), format=kind, origin=origin)


def raw_image(msg: Any) -> LazyImage:
    """sensor_msgs/Image to RGB uint8 (vectorised; row padding and 16-bit endianness handled)."""
    enc = str(msg.encoding).lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h * step > data.size:
        raise ValueError(f"Image data is {data.size} bytes, expected {h * step} ({h}x{step})")
    rows = data[: h * step].reshape(h, step)
    if enc in {"rgb8", "bgr8", "8uc3", "rgba8", "bgra8", "8uc4"}:
        ch = 4 if enc in {"rgba8", "bgra8", "8uc4"} else 3
        px = rows[:, : w * ch].reshape(h, w, ch)
        code = {
            "rgb8": None,
            "bgr8": cv2.COLOR_BGR2RGB,
            "8uc3": cv2.COLOR_BGR2RGB,
            "rgba8": cv2.COLOR_RGBA2RGB,
            "bgra8": cv2.COLOR_BGRA2RGB,
            "8uc4": cv2.COLOR_BGRA2RGB,
        }[enc]
        rgb = px.copy() if code is None else cv2.cvtColor(px, code)
    elif enc in {"mono8", "8uc1"}:
        rgb = np.repeat(rows[:, :w, None], 3, axis=2)
    elif enc in {"mono16", "16uc1"}:
        dt = ">u2" if int(msg.is_bigendian) else "<u2"
        v = rows[:, : w * 2].copy().view(dt).reshape(h, w)
        rgb = np.repeat((v >> 8).astype(np.uint8)[:, :, None], 3, axis=2)
    elif enc.startswith("bayer_") and enc.endswith("8"):
        code = {
            "bayer_rggb8": cv2.COLOR_BayerBG2RGB,
            "bayer_bggr8": cv2.COLOR_BayerRG2RGB,
            "bayer_gbrg8": cv2.COLOR_BayerGR2RGB,
            "bayer_grbg8": cv2.COLOR_BayerGB2RGB,
        }[enc]
        rgb = cv2.cvtColor(np.ascontiguousarray(rows[:, :w]), code)
    elif enc in {"yuv422", "uyvy", "yuv422_yuy2", "yuyv"}:
        code = cv2.COLOR_YUV2RGB_UYVY if enc in {"yuv422", "uyvy"} else cv2.COLOR_YUV2RGB_YUYV
        rgb = cv2.cvtColor(np.ascontiguousarray(rows[:, : w * 2].reshape(h, w, 2)), code)
    else:
        raise ValueError(f"unsupported Image encoding {msg.encoding!r}")
    return LazyImage.from_rgb(rgb)
