"""The inputs statement (issue 13): each role found (topic), derived (the human command from the
odometry twist when there is no command topic) or absent with what it costs; the final pose for
a goal at the run's end. Bags written here with rosbags."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.recording.direct import MS, T0, Msgs, _Out, husky_ros1
from vilam_viz.recording import RecordingConfig, open_recording
from vilam_viz.recording.report import format_report, inspect_recording
from vilam_viz.types import Pose2D, Twist2D

CAM = {"camera": {"width": 64, "height": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24}}


def _camera_and_odometry(path: Path) -> list[tuple[int, float, float]]:
    """15 Hz colour images and 50 Hz odometry with a changing twist; no command, no scan."""
    m = Msgs(ros1=True)
    twists = []
    with _Out(path, m) as w:
        for k in range(60):
            t = T0 + k * 20 * MS
            v, wz = 0.5 + 0.01 * k, -0.1
            w.put("/odom", "nav_msgs/msg/Odometry", t, m.odom(t, 0.02 * k, 0.0, 0.0, v, wz))
            twists.append((t, v, wz))
            if k % 3 == 0:
                w.put(
                    "/camera/color/image_raw/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    t,
                    m.jpeg(t, k),
                )
    return twists


def test_command_derived_from_odometry_and_absent_roles_stated(tmp_path: Path) -> None:
    path = tmp_path / "no_cmd.bag"
    twists = _camera_and_odometry(path)
    cfg = RecordingConfig.model_validate(CAM)
    with open_recording(path, cfg) as rec:
        lines = {x.role: x for x in rec.info.inputs}
        frames = list(rec.frames())
        final = rec.final_pose()
        text = format_report(inspect_recording(rec))
    assert lines["command"].status == "derived"
    assert lines["command"].source == "from the odometry twist of /odom"
    assert lines["scan"].status == "absent"
    assert "no LiDAR: collision check off" in lines["scan"].costs[0]
    assert lines["camera"].status == "assumed"  # no CameraInfo, configured size matches
    assert "command: derived from the odometry twist of /odom" in text
    by_time = {t: (v, w) for t, v, w in twists}
    for f in frames:
        assert f.command_source == "odometry" and not f.command_stale
        assert f.command == pytest.approx(Twist2D(*by_time[f.stamp_ns]))
    assert final == (twists[-1][0], pytest.approx(Pose2D(0.02 * 59, 0.0, 0.0)))
    # turned off: no command, said so
    off = RecordingConfig.model_validate({**CAM, "derive_command": False})
    with open_recording(path, off) as rec:
        assert {x.role: x.status for x in rec.info.inputs}["command"] == "absent"
        f = next(iter(rec.frames()))
    assert f.command is None and f.command_source == "none"


def test_a_full_recording_states_every_role_found(tmp_path: Path) -> None:
    w = husky_ros1(tmp_path / "h.bag", seconds=0.5)
    with open_recording(w.path) as rec:
        lines = {x.role: x for x in rec.info.inputs}
        f = next(iter(rec.frames()))
    assert {r: x.status for r, x in lines.items()} == {
        "image": "found",
        "camera": "found",
        "odometry": "found",
        "command": "found",
        "scan": "found",
        "goal": "absent",
        "imu": "found",
    }
    assert lines["command"].source == "/joy_teleop/cmd_vel"
    assert lines["camera"].source == "/camera/color/camera_info"
    assert f.command_source == "recorded"
