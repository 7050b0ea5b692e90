"""RecordingWriter: every format round-trips through rosbags, atomically and byte-deterministically."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from tests.recording.synth import DT, T0, make_frames, pose_at
from vilam_viz.errors import RecordingError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.recording import RecordingWriter, write_frames

CASES = [
    ("ros1", "run.bag"),
    ("ros2-mcap", "run_mcap"),
    ("ros2-sqlite3", "run_sqlite"),
    ("ros2-mcap", "bare.mcap"),
    ("ros2-sqlite3", "bare.db3"),
]


def _digest(p: Path) -> dict[str, str]:
    files = sorted(x for x in (p.rglob("*") if p.is_dir() else [p]) if x.is_file())
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


@pytest.mark.parametrize(("fmt", "name"), CASES)
def test_roundtrip_values(tmp_path: Path, fmt: str, name: str) -> None:
    frames = list(make_frames(8))
    out = write_frames(tmp_path / name, frames, fmt)  # type: ignore[arg-type]
    assert out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temp files left behind"
    with AnyReader([out]) as r:
        counts = {t: i.msgcount for t, i in r.topics.items()}
        assert counts == {
            "/camera/color/image_raw/compressed": 8,
            "/camera/color/camera_info": 8,
            "/husky_velocity_controller/odom": 8,
            "/joy_teleop/cmd_vel": 8,
            "/front/scan": 8,
            "/move_base_simple/goal": 1,  # written when it changes
            "/vilam/ground_truth": 8,
        }
        odom = [c for c in r.connections if c.topic == "/husky_velocity_controller/odom"]
        for k, (conn, t, raw) in enumerate(r.messages(connections=odom)):
            m = r.deserialize(raw, conn.msgtype)
            assert t == T0 + k * DT
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t
            p = pose_at(k)
            q = m.pose.pose.orientation
            assert m.pose.pose.position.x == pytest.approx(p.x)
            assert 2 * np.arctan2(q.z, q.w) == pytest.approx(p.yaw)
            assert m.twist.twist.linear.x == pytest.approx(1.0)
        info = [c for c in r.connections if c.topic == "/camera/color/camera_info"]
        conn, _, raw = next(r.messages(connections=info))
        ci = r.deserialize(raw, conn.msgtype)
        K = ci.K if fmt == "ros1" else ci.k
        assert (ci.width, ci.height) == (64, 48)
        assert np.allclose(np.asarray(K).reshape(3, 3), frames[0].camera.K)  # type: ignore[union-attr]
        gt_conn = [c for c in r.connections if c.topic == "/vilam/ground_truth"]
        conn, _, raw = next(r.messages(connections=gt_conn))
        assert (
            GroundTruth.from_json(r.deserialize(raw, conn.msgtype).data) == frames[0].ground_truth
        )
        img = [c for c in r.connections if c.topic == "/camera/color/image_raw/compressed"]
        conn, _, raw = next(r.messages(connections=img))
        m = r.deserialize(raw, conn.msgtype)
        assert m.format == "jpeg" and bytes(m.data[:2]) == b"\xff\xd8"


@pytest.mark.parametrize(("fmt", "name"), CASES)
def test_same_frames_give_identical_bytes(tmp_path: Path, fmt: str, name: str) -> None:
    a = write_frames(tmp_path / "a" / name, make_frames(6), fmt)  # type: ignore[arg-type]
    b = write_frames(tmp_path / "b" / name, make_frames(6), fmt)  # type: ignore[arg-type]
    assert _digest(a) == _digest(b)


def test_encoded_bytes_are_reused(tmp_path: Path) -> None:
    from vilam_viz.recording import LazyImage

    frame = next(make_frames(1))
    jpeg = b"\xff\xd8" + b"not really a jpeg" + b"\xff\xd9"
    frame = type(frame)(**{**frame.__dict__, "image": LazyImage(encoded=jpeg, format="jpeg")})
    out = write_frames(tmp_path / "x.bag", [frame])
    with AnyReader([out]) as r:
        conn = next(c for c in r.connections if c.msgtype.endswith("CompressedImage"))
        _, _, raw = next(r.messages(connections=[conn]))
        assert r.deserialize(raw, conn.msgtype).data.tobytes() == jpeg


def test_failure_keeps_previous_file(tmp_path: Path) -> None:
    target = write_frames(tmp_path / "keep.bag", make_frames(3))
    before = target.read_bytes()
    with pytest.raises(RuntimeError), RecordingWriter(target) as w:
        for f in make_frames(2):
            w.write_frame(f)
        raise RuntimeError("simulated crash mid-write")
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.bag"]


def test_overwrite_folder_and_refuse(tmp_path: Path) -> None:
    d = write_frames(tmp_path / "dir", make_frames(2), "ros2-mcap")
    d = write_frames(tmp_path / "dir", make_frames(4), "ros2-mcap")
    with AnyReader([d]) as r:
        assert r.message_count == 4 * 7 - 3  # goal written once
    with pytest.raises(RecordingError, match="exists already"):
        RecordingWriter(d, "ros2-mcap", overwrite=False).open()


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="unknown recording format"):
        RecordingWriter(tmp_path / "x.bag", "ros3")  # type: ignore[arg-type]
    with pytest.raises(RecordingError, match=r"must be a \.bag"):
        RecordingWriter(tmp_path / "x.mcap", "ros1")
    with pytest.raises(RecordingError, match="unknown topic roles"):
        RecordingWriter(tmp_path / "x.bag", topics={"camera": "/c"})


def test_twist_stamped_and_topic_override(tmp_path: Path) -> None:
    from vilam_viz.types import Twist2D

    with RecordingWriter(
        tmp_path / "cp",
        "ros2-mcap",
        topics={"command": "/a200_0000/cmd_vel"},
        command_type="twist_stamped",
    ) as w:
        w.write_command(T0, Twist2D(0.7, -0.3))
    with AnyReader([tmp_path / "cp"]) as r:
        conn = r.connections[0]
        assert (conn.topic, conn.msgtype) == (
            "/a200_0000/cmd_vel",
            "geometry_msgs/msg/TwistStamped",
        )
        _, t, raw = next(r.messages())
        m = r.deserialize(raw, conn.msgtype)
        assert (m.twist.linear.x, m.twist.angular.z) == pytest.approx((0.7, -0.3))
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t == T0


@pytest.mark.parametrize(
    ("fmt", "name", "compression"),
    [
        ("ros1", "c.bag", "lz4"),
        ("ros1", "c.bag", "bz2"),
        ("ros2-mcap", "c", "zstd"),
        ("ros2-sqlite3", "c.db3", "zstd"),
    ],
)
def test_compressed_output_reads_back(
    tmp_path: Path, fmt: str, name: str, compression: str
) -> None:
    from vilam_viz.recording import open_recording

    src = list(make_frames(5))
    out = write_frames(tmp_path / name, src, fmt, compression=compression)  # type: ignore[arg-type]
    with open_recording(out) as rec:
        got = list(rec.frames())
    assert len(got) == 5
    for g, f in zip(got, src, strict=True):
        assert g.pose == pytest.approx(f.pose)
    with pytest.raises(RecordingError, match="not available"):
        RecordingWriter(tmp_path / "x.bag", "ros1", compression="zstd")
