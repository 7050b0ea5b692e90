"""open_recording on bags written by our writer and straight by rosbags/mcap: roles, frame counts,
interpolated poses and held commands checked against the values written."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin

from tests.recording.direct import (
    MS,
    T0,
    Msgs,
    _Out,
    bag_to_ros1_mcap,
    clearpath_ros2,
    husky_ros1,
    scand_jackal,
)
from tests.recording.synth import DT, make_frames, pose_at
from tests.recording.synth import T0 as S0
from vilam_viz.errors import RecordingError
from vilam_viz.recording import RecordingConfig, RecordingWriter, open_recording, write_frames
from vilam_viz.types import Pose2D, Twist2D

# The 64×48 test images carry no CameraInfo: a camera of their size is configured (else refused).
SMALL = RecordingConfig.model_validate(
    {"camera": {"width": 64, "height": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24}}
)


def expected_odom(odom: list[tuple[int, float, float, float, float, float]], t: int) -> list[float]:
    """Linear interpolation of the written odometry at t (yaw stays small here, so no wrap)."""
    times = np.array([o[0] for o in odom])
    i = int(np.searchsorted(times, t, side="right")) - 1
    (ta, *a), (tb, *b) = odom[i], odom[min(i + 1, len(odom) - 1)]
    frac = 0.0 if tb == ta else (t - ta) / (tb - ta)
    return [pa + frac * (pb - pa) for pa, pb in zip(a, b, strict=True)]


WRITER_CASES = [
    ("ros1", "w.bag"),
    ("ros2-mcap", "w_mcap"),
    ("ros2-sqlite3", "w_sqlite"),
    ("ros2-mcap", "w.mcap"),
]


@pytest.mark.parametrize(("fmt", "name"), WRITER_CASES)
def test_writer_roundtrip_frames(tmp_path: Path, fmt: str, name: str) -> None:
    src = list(make_frames(12))
    path = write_frames(tmp_path / name, src, fmt)  # type: ignore[arg-type]
    with open_recording(path) as rec:
        roles = {r: c.topic for r, c in rec.info.roles.items()}
        assert roles == {
            "image": "/camera/color/image_raw/compressed",
            "camera_info": "/camera/color/camera_info",
            "odometry": "/husky_velocity_controller/odom",
            "command": "/joy_teleop/cmd_vel",
            "scan": "/front/scan",
            "goal": "/move_base_simple/goal",
            "ground_truth": "/vilam/ground_truth",
        }
        frames = list(rec.frames())
    assert [f.index for f in frames] == list(range(12))
    for f, s in zip(frames, src, strict=True):
        assert f.stamp_ns == s.stamp_ns
        assert f.pose == pytest.approx(s.pose)
        assert f.velocity == pytest.approx(s.velocity)
        assert f.command == pytest.approx(s.command) and f.command_stale is False
        assert f.goal == pytest.approx(s.goal)
        assert f.ground_truth == s.ground_truth
        assert f.scan is not None and f.scan.stamp_ns == s.stamp_ns
        assert np.allclose(f.scan.ranges, s.scan.ranges)  # type: ignore[union-attr]
        assert f.camera is not None and np.allclose(f.camera.K, s.camera.K)  # type: ignore[union-attr]
        # JPEG is lossy: the decoded frame is close to what was written, not equal
        assert np.abs(f.image.rgb().astype(int) - s.image.rgb().astype(int)).mean() < 3
        assert f.recording_id == frames[0].recording_id != ""


def test_interpolation_and_command_hold(tmp_path: Path) -> None:
    """Odometry at 4 Hz between 10 Hz images is interpolated; a command stops at 0.3 s and goes stale."""
    path = tmp_path / "interp.bag"
    img = next(make_frames(1)).image
    with RecordingWriter(path) as w:
        for i in range(20):
            w.write_image(S0 + i * DT, img)
        for k in range(8):  # 0 .. 1.75 s
            t = S0 + k * 250 * MS
            w.write_odometry(t, Pose2D(1.0 * k, -0.5 * k, 0.2 * k), Twist2D(0.1 * k, 0.0))
        for k in range(4):  # commands at 0, 0.1, 0.2, 0.3 s
            w.write_command(S0 + k * DT, Twist2D(0.5, 0.1 * k))
    with open_recording(path, SMALL) as rec:
        frames = list(rec.frames())
    assert len(frames) == 20
    for f in frames:
        s = (f.stamp_ns - S0) / 250e6  # position in odometry samples
        if s <= 7:
            assert f.pose == pytest.approx(Pose2D(s, -0.5 * s, 0.2 * s))
            assert f.velocity == pytest.approx(Twist2D(0.1 * s, 0.0))
        held = min(f.index, 3)
        assert f.command == pytest.approx(Twist2D(0.5, 0.1 * held))
        age = (f.stamp_ns - (S0 + held * DT)) / 1e9
        assert f.command_stale is (age > 0.5)
    assert frames[8].command_stale is False and frames[9].command_stale is True
    # past the last odometry sample (1.75 s) only the nearest within 50 ms is used
    assert frames[18].pose == pytest.approx(Pose2D(7.0, -3.5, 1.4))
    assert frames[19].pose is None


def test_odometry_gap_gives_no_pose(tmp_path: Path) -> None:
    path = tmp_path / "gap.bag"
    img = next(make_frames(1)).image
    with RecordingWriter(path) as w:
        for i in range(11):
            w.write_image(S0 + i * DT, img)
        w.write_odometry(S0, Pose2D(0, 0, 0))
        w.write_odometry(S0 + 1_000_000_000, Pose2D(1, 0, 0))  # 1 s apart > odom_max_gap_s
    with open_recording(path, SMALL) as rec:
        frames = list(rec.frames())
    assert frames[0].pose == Pose2D(0, 0, 0) and frames[10].pose == Pose2D(1, 0, 0)
    assert all(f.pose is None for f in frames[1:10])
    cfg = SMALL.model_copy(update={"odom_max_gap_s": 1.5})
    with open_recording(path, cfg) as rec:
        assert next(f for f in rec.frames() if f.index == 5).pose == pytest.approx(
            Pose2D(0.5, 0, 0)
        )


def test_husky_ros1_direct(tmp_path: Path) -> None:
    w = husky_ros1(tmp_path / "husky.bag")
    with open_recording(w.path) as rec:
        info = rec.info
        roles = {r: c.topic for r, c in info.roles.items()}
        assert roles["image"] == "/camera/color/image_raw/compressed"
        assert roles["odometry"] == "/husky_velocity_controller/odom"  # not /odometry/filtered
        assert roles["command"] == "/joy_teleop/cmd_vel"  # not the mux /cmd_vel
        assert roles["camera_info"] == "/camera/color/camera_info"
        assert roles["scan"] == "/front/scan" and roles["imu"] == "/imu/data"
        assert "/camera/aligned_depth_to_color/image_raw" in info.rejected
        assert info.clocks[roles["image"]].clock == "header"
        assert info.clocks[roles["image"]].offset_ns == 25 * MS
        assert info.clocks[roles["command"]].clock == "log"
        frames = list(rec.frames())
    assert [f.stamp_ns for f in frames] == w.image_times  # header stamps, not log times
    for f in frames:
        x, y, yaw, v, wz = expected_odom(w.odom, f.stamp_ns)
        assert f.pose == pytest.approx(Pose2D(x, y, yaw))
        assert f.velocity == pytest.approx(Twist2D(v, wz))
        # the Twist has only log time: it is moved onto the camera clock by the camera's 25 ms
        held = [c for c in w.commands if c[0] - 25 * MS <= f.stamp_ns]
        if held:
            assert f.command == pytest.approx(Twist2D(held[-1][1], held[-1][2]))
            assert f.command_stale is False
        else:
            assert f.command is None and f.command_stale is True
        assert f.camera is not None and np.allclose(f.camera.K.ravel(), w.K)
        assert f.image.rgb().shape == (48, 64, 3)


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_clearpath_ros2_direct(tmp_path: Path, storage: StoragePlugin) -> None:
    w = clearpath_ros2(tmp_path / "cp", storage=storage)
    with open_recording(w.path) as rec:
        roles = {r: c.topic for r, c in rec.info.roles.items()}
        assert roles == {
            "image": "/a200_0000/sensors/camera_0/color/image/compressed",
            "camera_info": "/a200_0000/sensors/camera_0/color/camera_info",
            "odometry": "/a200_0000/platform/odom",
            "command": "/a200_0000/joy_teleop/cmd_vel",
            "scan": "/a200_0000/sensors/lidar2d_0/scan",
            "imu": "/a200_0000/sensors/imu_0/data",
        }
        assert rec.info.roles["command"].msgtype == "geometry_msgs/msg/TwistStamped"
        frames = list(rec.frames())
    assert len(frames) == len(w.image_times) == 20
    for f in frames:
        exp = expected_odom(w.odom, f.stamp_ns)
        assert f.pose == pytest.approx(Pose2D(*exp[:3]))
        assert f.velocity == pytest.approx(Twist2D(*exp[3:]))
        held = [c for c in w.commands if c[0] <= f.stamp_ns]  # TwistStamped: header clock
        if held:
            assert f.command == pytest.approx(Twist2D(held[-1][1], held[-1][2]))
        else:
            assert f.command is None


def test_scand_jackal_joy_mapping(tmp_path: Path) -> None:
    w = scand_jackal(tmp_path / "jackal.bag")
    with open_recording(w.path, SMALL) as rec:
        roles = {r: c.topic for r, c in rec.info.roles.items()}
        assert roles["image"] == "/camera/rgb/image_raw/compressed"
        assert roles["command"] == "/bluetooth_teleop/joy"  # the human, not /navigation/cmd_vel
        assert roles["odometry"] == "/jackal_velocity_controller/odom"
        assert roles["scan"] == "/velodyne_2dscan"
        assert "/camera/depth/image_raw/compressed" in rec.info.rejected
        frames = list(rec.frames())
    assert len(frames) == len(w.image_times)
    checked = 0
    for f in frames:
        held = [j for j in w.joy if j[0] <= f.stamp_ns]
        if not held:
            continue
        axes = held[-1][1]
        v, wz = -1.6 * np.float32(axes[4]), -(math.pi / 2) * np.float32(axes[0])
        assert f.command == pytest.approx(Twist2D(float(v), float(wz)), rel=1e-6)
        checked += 1
    assert checked >= len(frames) - 1
    cfg = RecordingConfig.model_validate(
        {"joy": {"v_axis": 1, "v_scale": 2.0}, "camera": SMALL.camera.model_dump()}
    )
    with open_recording(w.path, cfg) as rec:
        assert all(f.command is None or f.command.v == 0.0 for f in rec.frames())  # axis 1 is 0


def test_ros1_profile_mcap_matches_the_bag(tmp_path: Path) -> None:
    w = husky_ros1(tmp_path / "h.bag", seconds=1.0)
    n = bag_to_ros1_mcap(w.path, tmp_path / "h_ros1.mcap")
    with open_recording(w.path) as a, open_recording(tmp_path / "h_ros1.mcap") as b:
        assert "ros1" in b.info.format and b.info.message_count == n
        assert {r: c.topic for r, c in a.info.roles.items()} == {
            r: c.topic for r, c in b.info.roles.items()
        }
        fa, fb = list(a.frames()), list(b.frames())
    assert len(fa) == len(fb) == 15
    for x, y in zip(fa, fb, strict=True):
        assert (x.stamp_ns, x.pose, x.command, x.command_stale) == (
            y.stamp_ns,
            y.pose,
            y.command,
            y.command_stale,
        )
        assert x.image.encoded == y.image.encoded


def test_split_ros1_bags_open_as_one(tmp_path: Path) -> None:
    frames = list(make_frames(10))
    a = write_frames(tmp_path / "part_0.bag", frames[:6])
    b = write_frames(tmp_path / "part_1.bag", frames[6:])
    with open_recording([a, b]) as rec:
        assert "2 files" in rec.info.format
        got = list(rec.frames())
    assert [f.stamp_ns for f in got] == [f.stamp_ns for f in frames]
    for f in got:
        assert f.pose == pytest.approx(pose_at(f.index))


def test_overrides_disabled_and_required_roles(tmp_path: Path) -> None:
    w = husky_ros1(tmp_path / "h.bag", seconds=0.5)
    cfg = RecordingConfig.model_validate(
        {"topics": {"command": "/cmd_vel"}, "disabled_roles": ["scan"]}
    )
    cfg.camera = SMALL.camera
    with open_recording(w.path, cfg) as rec:
        assert rec.info.roles["command"].topic == "/cmd_vel"
        assert rec.info.roles["command"].reason == "set in config (recording.topics.command)"
        assert "scan" not in rec.info.roles
        f = list(rec.frames())[-1]
        assert f.command == Twist2D(9.0, 9.0) and f.scan is None
    with pytest.raises(
        RecordingError, match=r"h\.bag: configured topic for odometry, '/nope', is not in"
    ):
        open_recording(w.path, RecordingConfig.model_validate({"topics": {"odometry": "/nope"}}))
    with pytest.raises(
        RecordingError, match="configured image topic /imu/data is sensor_msgs/msg/Imu"
    ):
        open_recording(w.path, RecordingConfig.model_validate({"topics": {"image": "/imu/data"}}))
    nogoal = RecordingConfig.model_validate({"required_roles": ["image", "goal"]})
    with (
        open_recording(w.path, nogoal) as rec,
        pytest.raises(RecordingError, match=r"h\.bag: no goal \(goal\) topic"),
    ):
        rec.frames()


def test_raw_images_and_depth_by_content(tmp_path: Path) -> None:
    """Raw Image streams decode to RGB; a 16UC1 stream is never the colour camera, whatever its name."""
    m = Msgs(ros1=False)
    path = tmp_path / "raw"
    with _Out(path, m) as w:
        for k in range(3):
            t = T0 + k * 100 * MS
            w.put("/front_cam/image", "sensor_msgs/msg/Image", t, m.image(t, "16UC1"))
            w.put("/cam/image_raw", "sensor_msgs/msg/Image", t, m.image(t, "bgr8"))
    with open_recording(path, SMALL) as rec:
        assert rec.info.roles["image"].topic == "/cam/image_raw"
        assert "16UC1" in rec.info.rejected["/front_cam/image"]
        frames = list(rec.frames())
    assert len(frames) == 3
    raw = (np.arange(48 * 64 * 3) % 251).astype(np.uint8).reshape(48, 64, 3)
    assert np.array_equal(frames[0].image.rgb(), raw[:, :, ::-1])  # BGR -> RGB
    # no CameraInfo: the configured camera, because its size is the image's
    assert rec.info.camera is not None and rec.info.camera.source == "config"
    assert frames[0].camera is not None and frames[0].camera.width == 64


def test_zero_header_stamps_fall_back_to_log_time(tmp_path: Path) -> None:
    m = Msgs(ros1=True)
    path = tmp_path / "zero.bag"
    with _Out(path, m) as w:
        for k in range(5):
            t = T0 + k * 100 * MS
            msg = m.jpeg(0, 10 * k)  # stamp 0, as some drivers publish
            w.put("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", t, msg)
    with open_recording(path, SMALL) as rec:
        clock = rec.info.clocks["/camera/color/image_raw/compressed"]
        assert clock.clock == "log" and "zero" in clock.reason
        assert [f.stamp_ns for f in rec.frames()] == [T0 + k * 100 * MS for k in range(5)]


def test_frames_is_lazy(tmp_path: Path) -> None:
    """The first Frame arrives before the stream has read the whole bag."""
    path = write_frames(tmp_path / "lazy.bag", make_frames(30))
    with open_recording(path) as rec:
        seen: list[int] = []
        inner = rec.source.messages

        def counting(topics):  # type: ignore[no-untyped-def]
            for item in inner(topics):
                seen.append(item[1])
                yield item

        rec.source.messages = counting  # type: ignore[method-assign]
        gen = rec.frames()
        first = next(gen)
        assert first.index == 0
        assert len(seen) < 30 * 7 / 2
        gen.close()


def test_inspect_reports_gaps_and_rates(tmp_path: Path) -> None:
    from vilam_viz.recording.report import format_report, inspect_recording

    path = tmp_path / "gappy.bag"
    img = next(make_frames(1)).image
    with RecordingWriter(path) as w:
        for i in range(40):
            if 10 <= i < 25:  # the camera drops out for 1.5 s
                continue
            w.write_image(S0 + i * DT, img)
        for k in range(80):
            w.write_odometry(S0 + k * 50 * MS, Pose2D(0, 0, 0))
    with open_recording(path) as rec:
        report = inspect_recording(rec)
    assert len(report.gaps) == 1
    assert report.gaps[0].startswith(
        "/camera/color/image_raw/compressed (image): no message for 1.60 s after t = 0.90 s"
    )
    assert rec.info.topics["/husky_velocity_controller/odom"].rate_hz == pytest.approx(
        79 / 3.95, rel=1e-3
    )
    text = format_report(report)
    assert "odometry     /husky_velocity_controller/odom" in text and "gaps:" in text
