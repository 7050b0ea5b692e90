"""A 3D LiDAR as the scan: PointCloud2 decoded with a numpy structured dtype, moved into the robot
frame (tf or the configured mount) and flattened to a 2D scan as ROS's `pointcloud_to_laserscan`."""

# Why here and not a library: the PointCloud2 readers (`sensor_msgs_py.point_cloud2`, ros_numpy)
# ship with ROS, not on PyPI, and `pointcloud_to_laserscan` is a C++ node. The decoding follows
# the message's own description — every `fields` entry (name, offset, datatype, count),
# `point_step`, `row_step` (row padding) and `is_bigendian` — through one numpy structured dtype,
# and the flattening is the node's per-point loop written over arrays:
#   keep finite points with min_height <= z <= max_height, range_min <= hypot(x, y) <= range_max
#   and angle_min <= atan2(y, x) <= angle_max; beam = int((angle - angle_min) / angle_increment);
#   each beam keeps its nearest point; beams without one are inf (or range_max + inf_epsilon).
# One difference: the node indexes one past its last beam when a point lies exactly at angle_max
# with (angle_max - angle_min) a whole number of increments; such a point is left out here.

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from vilam_viz.errors import RecordingError
from vilam_viz.recording.config import CloudScanConfig
from vilam_viz.types import LaserScan2D

# sensor_msgs/PointField datatypes -> numpy kinds
POINT_FIELD_TYPES: dict[int, str] = {
    1: "i1",
    2: "u1",
    3: "i2",
    4: "u2",
    5: "i4",
    6: "u4",
    7: "f4",
    8: "f8",
}


def cloud_dtype(msg: Any, names: Iterable[str] = ("x", "y", "z")) -> np.dtype:
    """The structured dtype of one point, holding `names` at their offsets (other fields and
    padding skipped by `itemsize = point_step`)."""
    order = ">" if bool(msg.is_bigendian) else "<"
    fields = {str(f.name): f for f in msg.fields}
    missing = [n for n in names if n not in fields]
    if missing:
        have = ", ".join(fields) or "none"
        raise ValueError(f"PointCloud2 has no field {missing[0]!r} (fields: {have})")
    formats, offsets = [], []
    for n in names:
        f = fields[n]
        kind = POINT_FIELD_TYPES.get(int(f.datatype))
        if kind is None:
            raise ValueError(f"PointCloud2 field {n!r} has unknown datatype {int(f.datatype)}")
        count = max(int(f.count), 1)
        formats.append((order + kind, (count,)) if count > 1 else order + kind)
        offsets.append(int(f.offset))
    return np.dtype(
        {
            "names": list(names),
            "formats": formats,
            "offsets": offsets,
            "itemsize": int(msg.point_step),
        }
    )


def cloud_points(msg: Any, names: Iterable[str] = ("x", "y", "z")) -> np.ndarray:
    """(height, width) structured array of a PointCloud2's points (only `names`), no copy of
    the points when rows are not padded."""
    names = tuple(names)
    dt = cloud_dtype(msg, names)
    h, w = int(msg.height), int(msg.width)
    step, row = int(msg.point_step), int(msg.row_step)
    raw = msg.data if isinstance(msg.data, np.ndarray) else np.frombuffer(bytes(msg.data), np.uint8)
    raw = raw.view(np.uint8).reshape(-1)
    if w and (row < w * step or step < dt.itemsize):
        raise ValueError(f"PointCloud2 row_step {row} < width {w} x point_step {step}")
    if raw.size < h * row:
        raise ValueError(f"PointCloud2 holds {raw.size} bytes, height x row_step is {h * row}")
    if h * w == 0:
        return np.zeros((h, w), dtype=dt)
    rows = raw[: h * row].reshape(h, row)[:, : w * step]
    return np.ascontiguousarray(rows).view(dt).reshape(h, w)


def cloud_xyz(msg: Any) -> np.ndarray:
    """(N, 3) float64 x, y, z of every point in the cloud's frame (NaN points kept)."""
    pts = cloud_points(msg).reshape(-1)
    out = np.empty((len(pts), 3), dtype=np.float64)
    for i, name in enumerate("xyz"):
        col = pts[name]
        out[:, i] = col if col.ndim == 1 else col[:, 0]  # a field with count > 1: its first
    return out


def cloud_to_scan(xyz: np.ndarray, stamp_ns: int, cfg: CloudScanConfig) -> LaserScan2D:
    """The 2D scan `pointcloud_to_laserscan` makes of points already in the target frame."""
    n = math.ceil((cfg.angle_max - cfg.angle_min) / cfg.angle_increment)
    fill = math.inf if cfg.use_inf else cfg.range_max + cfg.inf_epsilon
    ranges = np.full(n, fill, dtype=np.float64)
    with np.errstate(invalid="ignore"):  # NaN compares False: NaN points drop out
        z = xyz[:, 2]
        band = (z >= cfg.min_height) & (z <= cfg.max_height)  # first: most points go here
        x, y = xyz[band, 0], xyz[band, 1]
        r = np.hypot(x, y)
        a = np.arctan2(y, x)
        ok = (r >= cfg.range_min) & (r <= cfg.range_max) & (a >= cfg.angle_min)
        ok &= a <= cfg.angle_max
        idx = ((a[ok] - cfg.angle_min) / cfg.angle_increment).astype(np.int64)
    r = r[ok]
    inside = idx < n
    np.minimum.at(ranges, idx[inside], r[inside])
    return LaserScan2D(
        stamp_ns=stamp_ns,
        ranges=ranges.astype(np.float32),
        angle_min=float(cfg.angle_min),
        angle_increment=float(cfg.angle_increment),
        range_min=float(cfg.range_min),
        range_max=float(cfg.range_max),
    )


def mount_matrix(mount: list[float]) -> np.ndarray:
    """4x4 pose of x, y, z, roll, pitch, yaw (ROS's fixed-axis RPY: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    x, y, z, roll, pitch, yaw = (float(v) for v in mount)
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    m = np.eye(4)
    m[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    m[:3, 3] = [x, y, z]
    return m


def _transform_matrix(tf: Any) -> np.ndarray:
    q, t = tf.transform.rotation, tf.transform.translation
    w, x, y, z = float(q.w), float(q.x), float(q.y), float(q.z)
    norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = [float(t.x), float(t.y), float(t.z)]
    return m


def frame_name(frame: str) -> str:
    """A tf frame id without the leading '/' ROS 1 (tf before tf2) allowed."""
    return str(frame).lstrip("/")


def chain(
    transforms: Iterable[tuple[str, Any]], source: str, target: str
) -> tuple[np.ndarray, str] | None:
    """The 4x4 matrix taking `source`-frame points into `target`, composed along the tf tree
    from (topic, TransformStamped) pairs (the first transform of each edge), and the topics it
    used; None when the frames are not connected."""
    source, target = frame_name(source), frame_name(target)
    edges: dict[str, list[tuple[str, np.ndarray, str]]] = {}
    seen: set[tuple[str, str]] = set()
    for topic, tf in transforms:
        parent, child = frame_name(tf.header.frame_id), frame_name(tf.child_frame_id)
        if (parent, child) in seen or parent == child:
            continue
        seen.add((parent, child))
        m = _transform_matrix(tf)  # child -> parent
        edges.setdefault(child, []).append((parent, m, topic))
        edges.setdefault(parent, []).append((child, np.linalg.inv(m), topic))
    if source == target:
        return np.eye(4), ""
    todo = deque([(source, np.eye(4), frozenset[str]())])
    visited = {source}
    while todo:
        frame, m, used = todo.popleft()
        for nxt, step, topic in edges.get(frame, []):
            if nxt in visited:
                continue
            total = step @ m
            if nxt == target:
                return total, ", ".join(sorted(used | {topic}))
            visited.add(nxt)
            todo.append((nxt, total, used | {topic}))
    return None


@dataclass(frozen=True)
class CloudScan:
    """How the scan is derived from a PointCloud2 topic: the cloud's frame, the transform into
    the target frame and where it came from."""

    topic: str
    frame: str
    matrix: np.ndarray  # 4x4, cloud frame -> target frame
    source: str  # "tf (/tf_static)" or "the configured mount (recording.cloud_scan.mount)"
    cfg: CloudScanConfig

    def scan(self, msg: Any, stamp_ns: int, origin: str) -> LaserScan2D:
        """One cloud message as the derived scan (a bad layout: one line naming `origin`)."""
        try:
            xyz = cloud_xyz(msg)
        except ValueError as err:
            raise RecordingError(f"{origin}: {err}") from err
        m = self.matrix
        return cloud_to_scan(xyz @ m[:3, :3].T + m[:3, 3], stamp_ns, self.cfg)

    def text(self) -> str:
        """What the inputs statement says of the derivation."""
        c = self.cfg
        beams = math.ceil((c.angle_max - c.angle_min) / c.angle_increment)
        return (
            f"pointcloud_to_laserscan: {self.frame or '?'} → {c.target_frame} by {self.source}; "
            f"height band {c.min_height:g}–{c.max_height:g} m; {beams} beams of "
            f"{math.degrees(c.angle_increment):.2f}° over {math.degrees(c.angle_min):.0f}°…"
            f"{math.degrees(c.angle_max):.0f}°; range {c.range_min:g}–{c.range_max:g} m "
            "(recording.cloud_scan)"
        )
