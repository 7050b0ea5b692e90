"""Bags written straight with rosbags' writers and typestore classes (not our RecordingWriter), with
the topic names real robots use: Husky ROS 1 + RealSense, Clearpath ROS 2 (namespaced,
TwistStamped) and a SCAND Jackal (Joy). Each returns the values it wrote, for the tests to check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

T0 = 1_650_000_000_000_000_000
MS = 1_000_000


@dataclass
class Written:
    path: Path
    image_times: list[int] = field(default_factory=list)  # header stamps of the images
    odom: list[tuple[int, float, float, float, float, float]] = field(default_factory=list)
    commands: list[tuple[int, float, float]] = field(default_factory=list)  # (time, v, w)
    joy: list[tuple[int, list[float]]] = field(default_factory=list)
    K: np.ndarray = field(default_factory=lambda: np.array([500.0, 0, 32, 0, 500.0, 24, 0, 0, 1]))


class Msgs:
    """Message builders over one typestore, ROS 1 or ROS 2 field names."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.T = self.ts.types
        self.seq = 0

    def ser(self, msg: Any, typ: str) -> bytes:
        return bytes(
            self.ts.serialize_ros1(msg, typ) if self.ros1 else self.ts.serialize_cdr(msg, typ)
        )

    def header(self, t: int, frame: str = "base_link") -> Any:
        stamp = self.T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        self.seq += 1
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=self.seq, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(self, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
        return self.T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def quat(self, yaw: float) -> Any:
        return self.T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )

    def twist(self, v: float, w: float) -> Any:
        return self.T["geometry_msgs/msg/Twist"](linear=self.vec(v), angular=self.vec(z=w))

    def twist_stamped(self, t: int, v: float, w: float) -> Any:
        return self.T["geometry_msgs/msg/TwistStamped"](
            header=self.header(t), twist=self.twist(v, w)
        )

    def odom(self, t: int, x: float, y: float, yaw: float, v: float, w: float) -> Any:
        T = self.T
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=self.quat(yaw)
        )
        return T["nav_msgs/msg/Odometry"](
            header=self.header(t, "odom"),
            child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.twist(v, w), covariance=np.zeros(36)
            ),
        )

    def jpeg(self, t: int, shade: int, fmt: str = "rgb8; jpeg compressed bgr8") -> Any:
        img = np.full((48, 64, 3), shade, np.uint8)
        img[:, :, 2] = 255 - shade  # coloured, not grey
        ok, buf = cv2.imencode(".jpg", img)
        assert ok
        return self.T["sensor_msgs/msg/CompressedImage"](
            header=self.header(t, "camera"), format=fmt, data=buf.reshape(-1)
        )

    def image(self, t: int, encoding: str, h: int = 48, w: int = 64) -> Any:
        ch = {"bgr8": 3, "rgb8": 3, "mono8": 1, "16UC1": 2}[encoding]
        data = (np.arange(h * w * ch) % 251).astype(np.uint8)
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(t, "camera"),
            height=h,
            width=w,
            encoding=encoding,
            is_bigendian=0,
            step=w * ch,
            data=data,
        )

    def camera_info(self, t: int, K: np.ndarray) -> Any:
        T = self.T
        roi = T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        P = np.zeros(12)
        P[[0, 2, 5, 6, 10]] = K[[0, 2, 4, 5, 8]]
        fields = dict(
            zip(
                ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p"),
                (np.zeros(5), K.astype(float), np.eye(3).ravel(), P),
                strict=True,
            )
        )
        return T["sensor_msgs/msg/CameraInfo"](
            header=self.header(t, "camera"),
            height=48,
            width=64,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **fields,
        )

    def joy(self, t: int, axes: list[float]) -> Any:
        return self.T["sensor_msgs/msg/Joy"](
            header=self.header(t, "joy"),
            axes=np.array(axes, np.float32),
            buttons=np.zeros(8, np.int32),
        )

    def scan(self, t: int) -> Any:
        n = 90
        return self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(t, "laser"),
            angle_min=-math.pi / 2,
            angle_max=math.pi / 2,
            angle_increment=math.pi / (n - 1),
            time_increment=0.0,
            scan_time=0.1,
            range_min=0.1,
            range_max=30.0,
            ranges=np.full(n, 4.0, np.float32),
            intensities=np.zeros(0, np.float32),
        )

    def imu(self, t: int) -> Any:
        z9 = np.zeros(9)
        return self.T["sensor_msgs/msg/Imu"](
            header=self.header(t, "imu"),
            orientation=self.quat(0.0),
            orientation_covariance=z9,
            angular_velocity=self.vec(),
            angular_velocity_covariance=z9,
            linear_acceleration=self.vec(z=9.81),
            linear_acceleration_covariance=z9,
        )


class _Out:
    """One writer for both ROS 1 and rosbag2, adding connections on first use."""

    def __init__(self, path: Path, m: Msgs, storage: StoragePlugin | None = None) -> None:
        self.m = m
        self.w: Any = (
            Writer1(path)
            if m.ros1
            else Writer2(path, version=9, storage_plugin=storage or StoragePlugin.MCAP)
        )
        self.conns: dict[str, Any] = {}

    def __enter__(self) -> _Out:
        self.w.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.w.close()

    def put(self, topic: str, typ: str, t_log: int, msg: Any) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, typ, typestore=self.m.ts)
        self.w.write(self.conns[topic], t_log, self.m.ser(msg, typ))


Out = _Out  # for tests that write their own topic mix with the same helpers


def _odom_at(t: int) -> tuple[float, float, float, float, float]:
    s = (t - T0) / 1e9
    return (0.8 * s, 0.1 * s * s, 0.3 * s, 0.8, 0.3)


def husky_ros1(path: Path, seconds: float = 2.0, latency_ms: int = 25) -> Written:
    """Husky ROS 1 + RealSense: colour JPEG 15 Hz with a depth stream beside it, wheel odometry
    50 Hz plus EKF odometry, the teleop Twist at 10 Hz (log time only) plus mux topics, front scan."""
    m = Msgs(ros1=True)
    out = Written(path)
    with _Out(path, m) as w:
        n = int(seconds * 150)  # 150 Hz base tick
        for k in range(n):
            t = T0 + k * 1_000_000_000 // 150
            if k % 10 == 0:  # 15 Hz camera, stamped latency_ms before it was logged
                w.put(
                    "/camera/color/image_raw/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    t + latency_ms * MS,
                    m.jpeg(t, k % 200),
                )
                w.put(
                    "/camera/aligned_depth_to_color/image_raw",
                    "sensor_msgs/msg/Image",
                    t + latency_ms * MS,
                    m.image(t, "16UC1"),
                )
                w.put(
                    "/camera/color/camera_info",
                    "sensor_msgs/msg/CameraInfo",
                    t + latency_ms * MS,
                    m.camera_info(t, out.K),
                )
                out.image_times.append(t)
            if k % 3 == 0:  # 50 Hz odometry
                x, y, yaw, v, wz = _odom_at(t)
                w.put(
                    "/husky_velocity_controller/odom",
                    "nav_msgs/msg/Odometry",
                    t + 2 * MS,
                    m.odom(t, x, y, yaw, v, wz),
                )
                w.put(
                    "/odometry/filtered",
                    "nav_msgs/msg/Odometry",
                    t + 2 * MS,
                    m.odom(t, -x, -y, 0.0, 0.0, 0.0),
                )
                out.odom.append((t, x, y, yaw, v, wz))
            if k % 15 == 5:  # 10 Hz teleop command (Twist: log time only)
                v, wz = 0.01 * k, -0.002 * k
                w.put("/joy_teleop/cmd_vel", "geometry_msgs/msg/Twist", t, m.twist(v, wz))
                w.put("/cmd_vel", "geometry_msgs/msg/Twist", t, m.twist(9.0, 9.0))
                w.put(
                    "/husky_velocity_controller/cmd_vel",
                    "geometry_msgs/msg/Twist",
                    t,
                    m.twist(9.0, 9.0),
                )
                out.commands.append((t, v, wz))
            if k % 15 == 0:
                w.put("/front/scan", "sensor_msgs/msg/LaserScan", t + 5 * MS, m.scan(t))
            if k % 2 == 0:
                w.put("/imu/data", "sensor_msgs/msg/Imu", t + MS, m.imu(t))
    return out


def clearpath_ros2(
    path: Path, seconds: float = 2.0, storage: StoragePlugin = StoragePlugin.MCAP
) -> Written:
    """Clearpath ROS 2 (Jazzy-style names under /a200_0000, TwistStamped commands)."""
    m = Msgs(ros1=False)
    out = Written(path)
    ns = "/a200_0000"
    with _Out(path, m, storage) as w:
        n = int(seconds * 60)
        for k in range(n):
            t = T0 + k * 1_000_000_000 // 60
            if k % 6 == 0:  # 10 Hz camera
                w.put(
                    f"{ns}/sensors/camera_0/color/image/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    t + 10 * MS,
                    m.jpeg(t, k % 200),
                )
                w.put(
                    f"{ns}/sensors/camera_0/color/camera_info",
                    "sensor_msgs/msg/CameraInfo",
                    t + 10 * MS,
                    m.camera_info(t, out.K),
                )
                w.put(
                    f"{ns}/sensors/camera_0/depth/image",
                    "sensor_msgs/msg/Image",
                    t + 10 * MS,
                    m.image(t, "16UC1"),
                )
                out.image_times.append(t)
            if k % 3 == 0:  # 20 Hz odometry
                x, y, yaw, v, wz = _odom_at(t)
                w.put(
                    f"{ns}/platform/odom",
                    "nav_msgs/msg/Odometry",
                    t + MS,
                    m.odom(t, x, y, yaw, v, wz),
                )
                w.put(
                    f"{ns}/platform/odom/filtered",
                    "nav_msgs/msg/Odometry",
                    t + MS,
                    m.odom(t, 0, 0, 0, 0, 0),
                )
                out.odom.append((t, x, y, yaw, v, wz))
            if k % 4 == 1:  # 15 Hz command, stamped
                v, wz = 0.02 * k, 0.001 * k
                w.put(
                    f"{ns}/joy_teleop/cmd_vel",
                    "geometry_msgs/msg/TwistStamped",
                    t + MS,
                    m.twist_stamped(t, v, wz),
                )
                w.put(
                    f"{ns}/cmd_vel",
                    "geometry_msgs/msg/TwistStamped",
                    t + MS,
                    m.twist_stamped(t, 5.0, 5.0),
                )
                out.commands.append((t, v, wz))
            if k % 6 == 3:
                w.put(f"{ns}/sensors/lidar2d_0/scan", "sensor_msgs/msg/LaserScan", t, m.scan(t))
                w.put(f"{ns}/sensors/imu_0/data", "sensor_msgs/msg/Imu", t, m.imu(t))
    return out


def scand_jackal(path: Path, seconds: float = 2.0) -> Written:
    """SCAND Jackal (ROS 1): Kinect RGB, jackal odometry, the Bluetooth joystick as Joy, the
    navigation stack's Twist beside it, 2D scans."""
    m = Msgs(ros1=True)
    out = Written(path)
    with _Out(path, m) as w:
        n = int(seconds * 60)
        for k in range(n):
            t = T0 + k * 1_000_000_000 // 60
            if k % 6 == 0:
                w.put(
                    "/camera/rgb/image_raw/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    t + 30 * MS,
                    m.jpeg(t, k % 200, "jpeg"),
                )
                w.put(
                    "/camera/depth/image_raw/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    t + 30 * MS,
                    m.jpeg(t, 0, "16UC1; compressedDepth png"),
                )
                out.image_times.append(t)
            if k % 2 == 0:
                x, y, yaw, v, wz = _odom_at(t)
                w.put(
                    "/jackal_velocity_controller/odom",
                    "nav_msgs/msg/Odometry",
                    t + MS,
                    m.odom(t, x, y, yaw, v, wz),
                )
                out.odom.append((t, x, y, yaw, v, wz))
            if k % 3 == 1:
                axes = [0.1 * math.sin(k / 10), 0.0, 0.0, 0.0, -0.5 + 0.001 * k, 0.0]
                w.put("/bluetooth_teleop/joy", "sensor_msgs/msg/Joy", t + MS, m.joy(t, axes))
                w.put("/navigation/cmd_vel", "geometry_msgs/msg/Twist", t, m.twist(7.0, 7.0))
                out.joy.append((t, axes))
            if k % 6 == 2:
                w.put("/velodyne_2dscan", "sensor_msgs/msg/LaserScan", t, m.scan(t))
                w.put("/imu/data_raw", "sensor_msgs/msg/Imu", t, m.imu(t))
    return out


def bag_to_ros1_mcap(bag: Path, out: Path) -> int:
    """Copy a ROS 1 bag's raw messages into an MCAP with the 'ros1' profile (ros1msg schemas)."""
    from mcap.writer import Writer
    from rosbags.highlevel import AnyReader
    from rosbags.typesys.msg import denormalize_msgtype

    n = 0
    with AnyReader([bag]) as r, out.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="ros1", library="test")
        chans: dict[int, int] = {}
        for c in r.connections:
            sid = w.register_schema(
                denormalize_msgtype(c.msgtype), "ros1msg", c.msgdef.data.encode()
            )
            chans[c.id] = w.register_channel(c.topic, "ros1", sid, {"md5sum": c.digest})
        for c, t, raw in r.messages():
            w.add_message(chans[c.id], t, bytes(raw), t, 0)
            n += 1
        w.finish()
    return n
