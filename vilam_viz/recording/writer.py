"""Write Frames and raw messages to a ROS 1 bag, a rosbag2 (mcap or sqlite3) folder, or a bare
.mcap/.db3."""

# The simulator and the tests use this. Output is atomic (built in a hidden temporary folder beside
# the target and renamed into place on a clean close; an exception leaves any earlier file intact)
# and deterministic: the same calls give byte-identical files, because every timestamp written is a
# message time and nothing depends on the wall clock.

from __future__ import annotations

import contextlib
import logging
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import cv2
import numpy as np
from rosbags.interfaces import Connection, Nodetype
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

import vilam_viz.recording.formats as formats
from vilam_viz.errors import RecordingError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.recording.frame import Frame
from vilam_viz.recording.topics import (
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    DEFAULT_TOPICS,
    IMU,
    LASER_SCAN,
    ODOMETRY,
    POSE_STAMPED,
    ROLES,
    STRING,
    TWIST,
    TWIST_STAMPED,
    Role,
)
from vilam_viz.types import LaserScan2D, Pose2D, Twist2D

log = logging.getLogger(__name__)

WriteFormat = Literal["ros1", "ros2-mcap", "ros2-sqlite3"]
FORMATS: tuple[WriteFormat, ...] = ("ros1", "ros2-mcap", "ros2-sqlite3")

_NUMPY_DTYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def build_message(ts: Typestore, msgtype: str, values: Mapping[str, Any] | None = None) -> Any:
    """Build a `msgtype` message of typestore `ts` from a (nested) dict, defaulting the rest.

    Field names are matched case-insensitively so one dict serves both stores (ROS 1 `K`,
    ROS 2 `k`); fields a store lacks (ROS 1 `Header.seq` given to ROS 2) are dropped.
    rosbags has no such helper: its message classes need every field spelled out.
    """
    values = dict(values or {})
    lower = {k.lower(): v for k, v in values.items()}
    _, fields = ts.fielddefs[msgtype]
    kwargs: dict[str, Any] = {}
    for name, (kind, sub) in fields:
        given = name in values or name.lower() in lower
        val = values[name] if name in values else lower.get(name.lower())
        kwargs[name] = _field_value(ts, kind, sub, val, given)
    return ts.types[msgtype](**kwargs)


def _field_value(ts: Typestore, kind: int, sub: Any, val: Any, given: bool) -> Any:
    if kind == Nodetype.BASE:
        typ = sub[0]
        if given:
            return val
        return "" if typ == "string" else (False if typ == "bool" else 0)
    if kind == Nodetype.NAME:
        return val if given and not isinstance(val, Mapping) else build_message(ts, sub, val)
    # ARRAY / SEQUENCE of something
    (ekind, esub), length = sub
    if ekind == Nodetype.BASE and esub[0] in _NUMPY_DTYPES:
        dtype = _NUMPY_DTYPES[esub[0]]
        if not given:
            return np.zeros(length if kind == Nodetype.ARRAY else 0, dtype=dtype)
        if isinstance(val, bytes | bytearray | memoryview):
            return np.frombuffer(val, dtype=dtype)
        return np.asarray(val, dtype=dtype)
    if not given:
        n = length if kind == Nodetype.ARRAY else 0
        return [_field_value(ts, ekind, esub, None, False) for _ in range(n)]
    return list(val)


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns) // 1_000_000_000, "nanosec": int(t_ns) % 1_000_000_000}


def _quat_z(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}


class RecordingWriter:
    """Write a recording; use as a context manager. Topics per role default to `DEFAULT_TOPICS`.

    `path` is a `.bag` file (ros1), a rosbag2 folder, or a bare `.mcap` / `.db3` file (ros2-*).
    `write_frame` writes every field the Frame has (pose=None means no odometry, and so on);
    write extra odometry/commands/scans at their own rates with the `write_*` methods.
    """

    def __init__(
        self,
        path: Path | str,
        fmt: WriteFormat = "ros1",
        topics: Mapping[str, str] | None = None,
        *,
        command_type: Literal["twist", "twist_stamped"] = "twist",
        jpeg_quality: int = 90,
        overwrite: bool = True,
        frame_ids: Mapping[str, str] | None = None,
        compression: Literal["none", "lz4", "bz2", "zstd"] = "none",
        chunk_bytes: int | None = None,
    ) -> None:
        self.path = Path(path)
        if fmt not in FORMATS:
            raise RecordingError(
                f"{self.path}: unknown recording format {fmt!r}; choose from {FORMATS}"
            )
        self.fmt: WriteFormat = fmt
        unknown = sorted(set(topics or {}) - set(ROLES))
        if unknown:
            raise RecordingError(
                f"{self.path}: unknown topic roles {unknown}; roles are {list(ROLES)}"
            )
        self.topics: dict[Role, str] = {**DEFAULT_TOPICS, **dict(topics or {})}  # type: ignore[dict-item]
        self.command_type = command_type
        self.jpeg_quality = int(jpeg_quality)
        self.overwrite = overwrite
        self.frame_ids = {
            "camera": "camera_color_optical_frame",
            "odom": "odom",
            "base": "base_link",
            "scan": "front_laser",
            "imu": "imu_link",
            **dict(frame_ids or {}),
        }
        target = next(t for t in formats.WRITE_TARGETS if t.name == fmt)
        target.check_path(self.path)
        self._bare = self.path.suffix.lower() == target.bare_suffix
        allowed = set(target.compressions)
        if compression not in allowed:
            raise RecordingError(
                f"{self.path}: compression {compression!r} is not available for {fmt}; "
                f"choose from {sorted(allowed)}"
            )
        self.compression = compression
        self.chunk_bytes = chunk_bytes
        self._target = target
        self._ros1 = target.ros1
        self.ts = get_typestore(Stores.ROS1_NOETIC if self._ros1 else Stores.ROS2_HUMBLE)
        self._writer: Any = None
        self._tmpdir: Path | None = None
        self._conns: dict[str, Connection] = {}
        self._seq: dict[str, int] = {}
        self._last_goal: Pose2D | None = None
        self.count = 0

    # -- lifecycle -------------------------------------------------------------------------

    def open(self) -> RecordingWriter:
        """Start writing (to a temporary name, renamed into place on close)."""
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists() and not self.overwrite:
                raise RecordingError(f"{self.path}: exists already (overwrite=False)")
            self._tmpdir = Path(
                tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=parent)
            )
        except OSError as err:
            raise RecordingError(
                f"{self.path}: cannot create output ({err.strerror or err})"
            ) from err
        inner = self._tmpdir / (self.path.stem if self._bare else self.path.name)
        self._writer = self._target.open(inner, self.compression, self.chunk_bytes)
        self._inner = inner
        self._writer.open()
        return self

    def close(self) -> Path:
        """Finish the file and move it into place; returns the final path."""
        if self._writer is None or self._tmpdir is None:
            raise RecordingError(f"{self.path}: writer is not open")
        try:
            self._writer.close()
            if self._bare:
                produced = self._inner / f"{self._inner.name}{self._target.bare_suffix}"
            else:
                produced = self._inner
            self._replace(produced)
        except OSError as err:
            raise RecordingError(
                f"{self.path}: cannot finish output ({err.strerror or err})"
            ) from err
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._writer = None
            self._tmpdir = None
        log.info("wrote %s (%s, %d messages)", self.path, self.fmt, self.count)
        return self.path

    def _replace(self, produced: Path) -> None:
        if self.path.exists() and (produced.is_dir() or self.path.is_dir()):
            # a folder cannot be replaced atomically: move the old one aside, then drop it
            assert self._tmpdir is not None
            trash = self._tmpdir / ".old"
            os.replace(self.path, trash)
            os.replace(produced, self.path)
        else:
            os.replace(produced, self.path)

    def abort(self) -> None:
        """Drop everything written so far; an existing file at `path` is left untouched."""
        if self._writer is not None:
            with contextlib.suppress(Exception):  # cleanup must not mask the original error
                self._writer.abort()
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
        self._writer = None
        self._tmpdir = None

    def __enter__(self) -> RecordingWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # -- raw messages ----------------------------------------------------------------------

    def write_message(self, topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        """Write any message (a typestore object, a dict of fields, or serialized bytes) at log time t_ns."""
        if self._writer is None:
            raise RecordingError(f"{self.path}: writer is not open (use it as a context manager)")
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.ts)
            self._conns[topic] = conn
        elif conn.msgtype != msgtype:
            raise RecordingError(
                f"{self.path}: topic {topic} is {conn.msgtype}, cannot write {msgtype}"
            )
        if isinstance(msg, Mapping):
            msg = build_message(self.ts, msgtype, msg)
        if isinstance(msg, bytes | bytearray | memoryview):
            data: bytes | memoryview = bytes(msg)
        elif self._ros1:
            data = self.ts.serialize_ros1(msg, msgtype)
        else:
            data = self.ts.serialize_cdr(msg, msgtype)
        self._writer.write(conn, int(t_ns), data)
        self.count += 1

    def _header(self, topic: str, t_ns: int, frame_id: str) -> dict[str, Any]:
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        return {"seq": seq, "stamp": _stamp(t_ns), "frame_id": frame_id}

    # -- typed messages --------------------------------------------------------------------

    def write_image(self, t_ns: int, image: Any) -> None:
        """CompressedImage from a LazyImage (its encoded bytes reused when present) or an RGB array."""
        topic = self.topics["image"]
        encoded = getattr(image, "encoded", None)
        fmt = getattr(image, "format", "jpeg")
        if encoded is None or fmt == "raw":
            rgb = image.rgb() if hasattr(image, "rgb") else np.asarray(image)
            bgr = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR)
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if not ok:
                raise RecordingError(f"{self.path}: cannot JPEG-encode image of shape {rgb.shape}")
            encoded, fmt = buf.tobytes(), "jpeg"
        msg = {
            "header": self._header(topic, t_ns, self.frame_ids["camera"]),
            "format": fmt,
            "data": encoded,
        }
        self.write_message(topic, COMPRESSED_IMAGE, t_ns, msg)

    def write_camera_info(self, t_ns: int, camera: Any) -> None:
        """A CameraInfo message for `camera` at `t_ns`."""
        topic = self.topics["camera_info"]
        K = np.asarray(camera.K, dtype=np.float64).reshape(3, 3)
        P = np.zeros((3, 4))
        P[:, :3] = K
        msg = {
            "header": self._header(topic, t_ns, self.frame_ids["camera"]),
            "height": camera.height,
            "width": camera.width,
            "distortion_model": "plumb_bob",
            "d": np.asarray(camera.D, dtype=np.float64).ravel() if len(camera.D) else np.zeros(5),
            "k": K.ravel(),
            "r": np.eye(3).ravel(),
            "p": P.ravel(),
        }
        self.write_message(topic, CAMERA_INFO, t_ns, msg)

    def write_odometry(self, t_ns: int, pose: Pose2D, twist: Twist2D | None = None) -> None:
        """An Odometry message (pose, and twist if given) at `t_ns`."""
        topic = self.topics["odometry"]
        tw = twist or Twist2D(0.0, 0.0)
        msg = {
            "header": self._header(topic, t_ns, self.frame_ids["odom"]),
            "child_frame_id": self.frame_ids["base"],
            "pose": {
                "pose": {"position": {"x": pose.x, "y": pose.y}, "orientation": _quat_z(pose.yaw)}
            },
            "twist": {"twist": {"linear": {"x": tw.v}, "angular": {"z": tw.w}}},
        }
        self.write_message(topic, ODOMETRY, t_ns, msg)

    def write_command(self, t_ns: int, twist: Twist2D) -> None:
        """The human's command, as Twist (Husky ROS 1) or TwistStamped (Clearpath ROS 2 Jazzy)."""
        topic = self.topics["command"]
        body = {"linear": {"x": twist.v}, "angular": {"z": twist.w}}
        if self.command_type == "twist_stamped":
            msg = {"header": self._header(topic, t_ns, self.frame_ids["base"]), "twist": body}
            self.write_message(topic, TWIST_STAMPED, t_ns, msg)
        else:
            self.write_message(topic, TWIST, t_ns, body)

    def write_scan(self, scan: LaserScan2D) -> None:
        """A LaserScan message at the scan's own stamp."""
        topic = self.topics["scan"]
        ranges = np.asarray(scan.ranges, dtype=np.float32)
        msg = {
            "header": self._header(topic, scan.stamp_ns, self.frame_ids["scan"]),
            "angle_min": float(scan.angle_min),
            "angle_max": float(scan.angle_min + scan.angle_increment * max(len(ranges) - 1, 0)),
            "angle_increment": float(scan.angle_increment),
            "range_min": float(scan.range_min),
            "range_max": float(scan.range_max),
            "ranges": ranges,
        }
        self.write_message(topic, LASER_SCAN, scan.stamp_ns, msg)

    def write_imu(self, t_ns: int, yaw_rate: float, accel_x: float = 0.0, yaw: float = 0.0) -> None:
        """An Imu message (yaw, yaw rate, forward acceleration) at `t_ns`."""
        topic = self.topics["imu"]
        msg = {
            "header": self._header(topic, t_ns, self.frame_ids["imu"]),
            "orientation": _quat_z(yaw),
            "angular_velocity": {"z": float(yaw_rate)},
            "linear_acceleration": {"x": float(accel_x), "z": 9.81},
        }
        self.write_message(topic, IMU, t_ns, msg)

    def write_goal(self, t_ns: int, goal: Pose2D) -> None:
        """A goal PoseStamped at `t_ns`."""
        topic = self.topics["goal"]
        msg = {
            "header": self._header(topic, t_ns, self.frame_ids["odom"]),
            "pose": {"position": {"x": goal.x, "y": goal.y}, "orientation": _quat_z(goal.yaw)},
        }
        self.write_message(topic, POSE_STAMPED, t_ns, msg)
        self._last_goal = goal

    def write_ground_truth(self, gt: GroundTruth, t_ns: int | None = None) -> None:
        """The ground-truth record at `t_ns` (default: its own stamp)."""
        self.write_message(
            self.topics["ground_truth"],
            STRING,
            gt.stamp_ns if t_ns is None else t_ns,
            {"data": gt.to_json()},
        )

    def write_frame(self, frame: Frame) -> None:
        """Write everything the Frame holds, stamped frame.stamp_ns (the scan keeps its own stamp).

        The goal is written when it changes (readers hold the last goal, as with a latched topic).
        """
        t = frame.stamp_ns
        self.write_image(t, frame.image)
        if frame.camera is not None:
            self.write_camera_info(t, frame.camera)
        if frame.pose is not None:
            self.write_odometry(t, frame.pose, frame.velocity)
        if frame.command is not None:
            self.write_command(t, frame.command)
        if frame.scan is not None:
            self.write_scan(frame.scan)
        if frame.goal is not None and frame.goal != self._last_goal:
            self.write_goal(t, frame.goal)
        if frame.ground_truth is not None:
            self.write_ground_truth(frame.ground_truth, t)


def write_frames(
    path: Path | str, frames: Iterable[Frame], fmt: WriteFormat = "ros1", **kwargs: Any
) -> Path:
    """Write a stream of Frames to `path` in `fmt`; extra keyword arguments go to RecordingWriter."""
    with RecordingWriter(path, fmt, **kwargs) as w:
        for frame in frames:
            w.write_frame(frame)
    return Path(path)
