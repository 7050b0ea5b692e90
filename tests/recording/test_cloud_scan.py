"""A 3D LiDAR as the scan (issue 27): PointCloud2 clouds written by rosbags in the layouts real
drivers use (x/y/z only; Velodyne's intensity and ring; Ouster's padded 48-byte points; organized
with padded rows; big-endian float64), with NaN points, decoded and flattened the way
`pointcloud_to_laserscan` does, each compared with a per-point reference loop written here."""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2

from tests.recording.direct import Msgs
from vilam_viz.recording import RecordingConfig, open_recording
from vilam_viz.recording.cloud import cloud_xyz, mount_matrix
from vilam_viz.recording.config import CloudScanConfig
from vilam_viz.recording.report import format_report, inspect_recording
from vilam_viz.recording.sources import default_typestore

PC2 = "sensor_msgs/msg/PointCloud2"
T0 = 1_650_000_000 * 10**9
F4, F8, U2, U4 = 7, 8, 4, 6

# name -> (fields as (name, offset, datatype), point_step, big-endian, height, row padding)
LAYOUTS: dict[str, tuple[list[tuple[str, int, int]], int, bool, int, int]] = {
    "xyz": ([("x", 0, F4), ("y", 4, F4), ("z", 8, F4)], 12, False, 1, 0),
    "velodyne_xyzi_ring": (
        [("x", 0, F4), ("y", 4, F4), ("z", 8, F4), ("intensity", 12, F4), ("ring", 16, U2)],
        18,
        False,
        1,
        0,
    ),
    "ouster_padded": (
        [
            ("x", 0, F4),
            ("y", 4, F4),
            ("z", 8, F4),
            ("intensity", 16, F4),
            ("t", 20, U4),
            ("reflectivity", 24, U2),
            ("ring", 26, U2),
            ("ambient", 28, U2),
            ("range", 32, U4),
        ],
        48,
        False,
        1,
        0,
    ),
    "ouster_organized_padded_rows": (
        [("x", 0, F4), ("y", 4, F4), ("z", 8, F4), ("intensity", 16, F4), ("ring", 26, U2)],
        48,
        False,
        16,
        20,
    ),
    "bigendian_float64": ([("z", 0, F8), ("x", 8, F8), ("y", 16, F8)], 28, True, 4, 4),
}
FMT = {F4: "f", F8: "d", U2: "H", U4: "I"}


def _points(n: int, seed: int) -> np.ndarray:
    """(n, 3) points around a robot: walls and people within 12 m, ground, sky, some NaN."""
    rng = np.random.default_rng(seed)
    p = np.column_stack(
        [rng.uniform(-12, 12, n), rng.uniform(-12, 12, n), rng.uniform(-1.0, 2.0, n)]
    )
    p[rng.random(n) < 0.08] = np.nan  # no return
    p[::97, 2] = np.nan  # NaN in one coordinate only
    return p


def _cloud(m: Msgs, layout: str, pts: np.ndarray, t: int, frame: str = "velodyne") -> Any:
    """A PointCloud2 holding `pts` in `layout`, with a marker in every other field."""
    fields, step, big, h, pad = LAYOUTS[layout]
    w = len(pts) // h
    order = ">" if big else "<"
    row = w * step + pad
    data = bytearray(b"\xab" * (h * row))  # padding bytes that are not zero
    for k in range(h * w):
        r, c = divmod(k, w)
        for name, off, dt in fields:
            value: float | int = pts[k, "xyz".index(name)] if name in "xyz" else 7
            struct.pack_into(order + FMT[dt], data, r * row + c * step + off, value)
    T = m.T
    return T[PC2](
        header=m.header(t, frame),
        height=h,
        width=w,
        fields=[
            T["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=d, count=1)
            for n, o, d in fields
        ],
        is_bigendian=big,
        point_step=step,
        row_step=row,
        data=np.frombuffer(bytes(data), np.uint8),
        is_dense=False,
    )


def _reference_xyz(msg: Any) -> list[tuple[float, float, float]]:
    """The points read one by one with struct, from the message's own field description."""
    order = ">" if msg.is_bigendian else "<"
    fields = {f.name: (f.offset, f.datatype) for f in msg.fields}
    data = bytes(msg.data)
    out = []
    for r in range(msg.height):
        for c in range(msg.width):
            base = r * msg.row_step + c * msg.point_step
            out.append(
                tuple(
                    struct.unpack_from(order + FMT[fields[n][1]], data, base + fields[n][0])[0]
                    for n in "xyz"
                )
            )
    return out


def _reference_scan(
    xyz: list[tuple[float, float, float]], m: np.ndarray, c: CloudScanConfig
) -> list[float]:
    """pointcloud_to_laserscan's loop, point by point (the transform applied per point)."""
    n = math.ceil((c.angle_max - c.angle_min) / c.angle_increment)
    ranges = [math.inf if c.use_inf else c.range_max + c.inf_epsilon] * n
    for px, py, pz in xyz:
        if math.isnan(px) or math.isnan(py) or math.isnan(pz):
            continue
        x = m[0, 0] * px + m[0, 1] * py + m[0, 2] * pz + m[0, 3]
        y = m[1, 0] * px + m[1, 1] * py + m[1, 2] * pz + m[1, 3]
        z = m[2, 0] * px + m[2, 1] * py + m[2, 2] * pz + m[2, 3]
        if z > c.max_height or z < c.min_height:
            continue
        rng = math.hypot(x, y)
        if rng < c.range_min or rng > c.range_max:
            continue
        angle = math.atan2(y, x)
        if angle < c.angle_min or angle > c.angle_max:
            continue
        i = int((angle - c.angle_min) / c.angle_increment)
        if i < n and rng < ranges[i]:
            ranges[i] = rng
    return ranges


def _write(path: Path, kind: str, layout: str, tf: bool, laserscan: bool = False) -> list[Any]:
    """A recording with a camera (CameraInfo beside it), odometry, a 3D LiDAR at 10 Hz and,
    with `tf`, /tf_static: base_link -> top_plate -> velodyne (a chain of two). Returns the
    clouds written (as messages)."""
    m = Msgs(ros1=kind == "ros1")
    w: Any = (
        Writer1(path)
        if kind == "ros1"
        else Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP)
    )
    clouds = []
    conns: dict[str, Any] = {}

    def put(topic: str, typ: str, t: int, msg: Any, ts: Any = m.ts) -> None:
        if topic not in conns:
            conns[topic] = w.add_connection(topic, typ, typestore=ts)
        raw = ts.serialize_ros1(msg, typ) if kind == "ros1" else ts.serialize_cdr(msg, typ)
        w.write(conns[topic], t, bytes(raw))

    T = m.T
    with w:
        if tf:

            def link(parent: str, child: str, xyz: tuple[float, ...], yaw: float) -> Any:
                return T["geometry_msgs/msg/TransformStamped"](
                    header=m.header(T0, parent),
                    child_frame_id=child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=m.vec(*xyz), rotation=m.quat(yaw)
                    ),
                )

            tfts = default_typestore(kind == "ros1")  # Noetic's store lacks tf2_msgs
            msg = tfts.types["tf2_msgs/msg/TFMessage"](
                transforms=[
                    link("base_link", "top_plate", (0.1, 0.0, 0.3), 0.0),
                    link("top_plate", "velodyne", (0.05, 0.02, 0.35), 0.2),
                ]
            )
            put("/tf_static", "tf2_msgs/msg/TFMessage", T0, msg, tfts)
        for k in range(10):
            t = T0 + k * 10**8
            put(
                "/camera/color/image_raw/compressed",
                "sensor_msgs/msg/CompressedImage",
                t,
                m.jpeg(t, 20 * k),
            )
            K = np.array([50.0, 0, 32, 0, 50.0, 24, 0, 0, 1])
            put("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", t, m.camera_info(t, K))
            put("/odom", "nav_msgs/msg/Odometry", t, m.odom(t, 0.1 * k, 0.0, 0.0, 1.0, 0.0))
            cloud = _cloud(m, layout, _points(64 * 16, k), t)
            put("/velodyne_points", PC2, t, cloud)
            clouds.append(cloud)
            if laserscan:
                put("/front/scan", "sensor_msgs/msg/LaserScan", t, m.scan(t))
    return clouds


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_cloud_fields_decode_as_the_reference_loop(tmp_path: Path, layout: str) -> None:
    path = tmp_path / "c.bag"
    _write(path, "ros1", layout, tf=False)
    with open_recording(path) as rec:
        dec = rec.source.decoder("/velodyne_points")
        msgs = [dec(raw) for _, _, raw in rec.source.messages(["/velodyne_points"])]
    assert len(msgs) == 10
    for msg in msgs:
        got = cloud_xyz(msg)
        want = np.array(_reference_xyz(msg), dtype=np.float64)
        assert got.shape == (msg.height * msg.width, 3)
        np.testing.assert_array_equal(got, want)  # NaN where NaN, bit for bit elsewhere
        assert np.isnan(got).any()


@pytest.mark.parametrize("kind", ["ros1", "ros2-mcap"])
@pytest.mark.parametrize("layout", ["xyz", "ouster_organized_padded_rows"])
def test_recording_derives_its_scan_from_the_point_cloud(
    tmp_path: Path, kind: str, layout: str
) -> None:
    path = tmp_path / ("v.bag" if kind == "ros1" else "v")
    clouds = _write(path, kind, layout, tf=True)
    with open_recording(path) as rec:
        info = rec.info
        assert info.roles["scan"].topic == "/velodyne_points"
        assert "a 2D scan is derived" in info.roles["scan"].reason
        cs = info.cloud_scan
        assert cs is not None and cs.frame == "velodyne" and cs.source == "tf (/tf_static)"
        frames = list(rec.frames())
    want_m = mount_matrix([0.1, 0.0, 0.3, 0, 0, 0]) @ mount_matrix([0.05, 0.02, 0.35, 0, 0, 0.2])
    np.testing.assert_allclose(cs.matrix, want_m, atol=1e-12)
    cfg = CloudScanConfig()
    assert len(frames) == 10
    for f, cloud in zip(frames, clouds, strict=True):
        assert f.scan is not None and len(f.scan.ranges) == 360
        want = np.array(_reference_scan(_reference_xyz(cloud), want_m, cfg), np.float32)
        np.testing.assert_allclose(f.scan.ranges, want, rtol=1e-6)
        assert np.isfinite(want).sum() > 100 and np.isinf(want).any()
        assert f.scan.angle_min == -math.pi and f.scan.range_min == 0.3
    (line,) = [x for x in info.inputs if x.role == "scan"]
    assert line.status == "derived" and line.source == "from the PointCloud2 /velodyne_points"
    assert line.detail == (
        "pointcloud_to_laserscan: velodyne → base_link by tf (/tf_static); height band 0.1–1.5 m; "
        "360 beams of 1.00° over -180°…180°; range 0.3–30 m (recording.cloud_scan)"
    )
    with open_recording(path) as rec:
        text = format_report(inspect_recording(rec))
    assert "scan: derived from the PointCloud2 /velodyne_points (pointcloud_to_laserscan:" in text
    assert "problems: none found" in text


def test_the_band_beams_and_mount_are_configurable_and_stated(tmp_path: Path) -> None:
    path = tmp_path / "v.bag"
    clouds = _write(path, "ros1", "velodyne_xyzi_ring", tf=False)
    band = {"min_height": -0.2, "max_height": 0.8, "angle_min": -1.5, "angle_max": 1.5}
    band |= {"angle_increment": 0.01, "range_min": 1.0, "range_max": 8.0, "use_inf": False}
    band |= {"mount": [0.2, 0.0, 0.5, 0.0, 0.1, -0.3]}
    cfg = RecordingConfig.model_validate({"cloud_scan": band})
    with open_recording(path, cfg) as rec:
        frames = list(rec.frames())
        info = rec.info
    cs = info.cloud_scan
    assert cs is not None and cs.source == "the configured mount (recording.cloud_scan.mount)"
    (p,) = [p for p in info.problems if "/velodyne_points" in p]
    assert p.startswith("/velodyne_points: no tf from velodyne to base_link in the recording")
    m = mount_matrix(band["mount"])
    for f, cloud in zip(frames, clouds, strict=True):
        want = _reference_scan(_reference_xyz(cloud), m, cfg.cloud_scan)
        assert len(want) == 300 and max(want) == 9.0  # range_max + inf_epsilon where no point
        np.testing.assert_allclose(f.scan.ranges, np.array(want, np.float32), rtol=1e-6)
    (line,) = [x for x in info.inputs if x.role == "scan"]
    assert "by the configured mount (recording.cloud_scan.mount); height band -0.2–0.8 m; 300 " in (
        line.detail
    )


def test_a_laserscan_wins_over_a_cloud_and_the_cloud_can_be_turned_off(tmp_path: Path) -> None:
    path = tmp_path / "both.bag"
    _write(path, "ros1", "xyz", tf=True, laserscan=True)
    with open_recording(path) as rec:
        assert rec.info.roles["scan"].topic == "/front/scan" and rec.info.cloud_scan is None
    only = tmp_path / "cloud.bag"
    _write(only, "ros1", "xyz", tf=True)
    off = RecordingConfig.model_validate({"cloud_scan": {"enabled": False}})
    with open_recording(only, off) as rec:
        assert "scan" not in rec.info.roles
        (line,) = [x for x in rec.info.inputs if x.role == "scan"]
        assert line.status == "absent"


def test_a_cloud_without_x_is_one_line_naming_file_topic_and_time(tmp_path: Path) -> None:
    from vilam_viz.errors import RecordingError

    path = tmp_path / "bad.bag"
    m = Msgs(ros1=True)
    cloud = _cloud(m, "xyz", _points(16, 0), T0)
    cloud.fields[0].name = "u"  # no x field
    with Writer1(path) as w:
        img = w.add_connection(
            "/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", typestore=m.ts
        )
        c = w.add_connection("/velodyne_points", PC2, typestore=m.ts)
        w.write(img, T0, m.ser(m.jpeg(T0, 10), "sensor_msgs/msg/CompressedImage"))
        w.write(c, T0, m.ser(cloud, PC2))
    cfg = RecordingConfig.model_validate({"camera": {"width": 64, "height": 48}})
    with open_recording(path, cfg) as rec, pytest.raises(RecordingError) as err:
        list(rec.frames())
    text = str(err.value)
    assert text.startswith(
        f"{path} /velodyne_points at log time {T0}: PointCloud2 has no field 'x'"
    )
    assert "\n" not in text
