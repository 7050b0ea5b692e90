"""Every replay states its inputs (issue 13): each role found (topic), derived (the human command
from the odometry twist; the goal from the human's later pose or the recording's final pose) or
absent, and what could not be computed; a planner without a scan says "no LiDAR: collision check
off" instead of reporting an admissible share. Also split bags on the CLI. Bags written here."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.cli import inproc
from tests.recording.direct import MS, T0, Msgs, _Out
from tests.recording.synth import make_frames
from tests.replay.fixtures import tiny_config, tiny_config_file
from tests.viz.rrd import rows
from vilam_viz.config import load_config
from vilam_viz.core.records import FrameResult
from vilam_viz.errors import RecordingError
from vilam_viz.figures.export import load_metrics, metrics_rows
from vilam_viz.recording import write_frames
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.run import replay_recording
from vilam_viz.viz import replay_sinks

CAMERA = {"width": 64, "height": 48, "fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0}


def _bag_without_command_scan_or_camera_info(path: Path, seconds: float = 3.0) -> Path:
    """A colour camera at 10 Hz and wheel odometry at 50 Hz, driving forward at 0.6 m/s."""
    m = Msgs(ros1=True)
    with _Out(path, m) as w:
        for k in range(int(seconds * 50)):
            t = T0 + k * 20 * MS
            x = 0.6 * k * 0.02
            w.put("/odom", "nav_msgs/msg/Odometry", t, m.odom(t, x, 0.0, 0.0, 0.6, 0.05))
            if k % 5 == 0:
                w.put(
                    "/camera/color/image_raw/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    t,
                    m.jpeg(t, k % 200),
                )
    return path


def _replay(bag: Path, out: Path, **over: Any) -> tuple[Any, list[FrameResult]]:
    cfg = tiny_config(out.parent, vlm={"source": "none"}, recording={"camera": CAMERA}, **over)
    seen: list[FrameResult] = []
    summary = replay_recording(bag, cfg, out, make_sinks=replay_sinks, on_frame=seen.append)
    return summary, seen


def test_a_bag_with_only_camera_and_odometry_states_what_it_lacks(tmp_path: Path) -> None:
    bag = _bag_without_command_scan_or_camera_info(tmp_path / "walk.bag")
    out = tmp_path / "run"
    summary, seen = _replay(bag, out)
    assert summary.status == "complete" and summary.frames == len(seen) > 10
    metrics = json.loads((out / "metrics.json").read_text())
    inputs = {x["role"]: x for x in metrics["inputs"]}
    assert inputs["command"]["status"] == "derived"
    assert inputs["command"]["source"] == "from the odometry twist of /odom"
    assert inputs["camera"]["status"] == "assumed"  # no CameraInfo, configured size = image size
    assert inputs["scan"]["status"] == "absent"
    assert inputs["goal"]["status"] == "derived" and "5 s later" in inputs["goal"]["source"]
    for m in metrics["methods"]:
        assert inputs[m]["detail"] == "no LiDAR: collision check off"
    notes = metrics["notes"]
    assert (
        "human: DERIVED from the odometry twist of /odom (no command topic in the recording)"
        in notes
    )
    assert not any(n == "human: the recorded teleoperation command" for n in notes)
    # the derived command is what the metrics compare against
    assert all(r.human is not None and r.human.v == pytest.approx(0.6) for r in seen)
    # config.yaml: the statement as comments, the file still a loadable config
    text = (out / "config.yaml").read_text()
    assert text.startswith("# inputs of this run") and "#   scan: absent" in text
    assert load_config(ReplayConfig, out / "config.yaml").recording.camera.width == 64
    # the .rrd summary says it too
    summary_text = rows(out / "replay.rrd", "/summary", static=True)["TextDocument:text"][-1][0]
    assert "no LiDAR: collision check off" in summary_text and "DERIVED" in summary_text
    # no 'admissible 100 %' in the table: a dash, because nothing was checked
    assert all(row["admissible"] is None for row in metrics_rows(load_metrics(out)))


def test_goal_at_the_recordings_final_pose(tmp_path: Path) -> None:
    bag = _bag_without_command_scan_or_camera_info(tmp_path / "walk.bag")
    _, seen = _replay(bag, tmp_path / "run", goal={"source": "final"})
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    goal = next(x for x in metrics["inputs"] if x["role"] == "goal")
    assert goal["status"] == "derived" and goal["source"].startswith(
        "the recording's final odometry pose (x 1.79 m"
    )
    assert {r.goal_source for r in seen} == {"final"}
    first = seen[0]  # robot at x = 0, final pose 1.79 m ahead
    assert first.goal[0] == pytest.approx(0.6 * 149 * 0.02, abs=1e-6) and first.goal[
        1
    ] == pytest.approx(0.0)


def test_no_camera_is_refused_before_a_run_folder_exists(tmp_path: Path) -> None:
    bag = _bag_without_command_scan_or_camera_info(tmp_path / "walk.bag", seconds=0.5)
    cfg = tiny_config(tmp_path, vlm={"source": "none"})  # a 640×480 camera for 64×48 images
    with pytest.raises(RecordingError, match=r"no CameraInfo .* its image is 64×48"):
        replay_recording(bag, cfg, tmp_path / "run", make_sinks=replay_sinks)
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_split_bags_on_the_command_line(tmp_path: Path) -> None:
    """Two parts of one recording named on the command line replay as one, merged by time. The
    CLI runs in-process (`tests.cli.inproc.run`: the run folder is the point;
    tests/cli/test_replay_cli.py runs replay as a subprocess)."""
    frames = list(make_frames(20, size=(48, 64)))
    a = write_frames(tmp_path / "part_0.bag", frames[:12])
    b = write_frames(tmp_path / "part_1.bag", frames[12:])
    cfg = tiny_config_file(tmp_path, vlm={"source": "oracle"})
    out = tmp_path / "run"
    with inproc.like_run_cli():
        r = inproc.run(
            "replay", str(a), str(b), "--config", str(cfg), "--out", str(out), "--no-rrd"
        )
    assert r.rc == 0, r.err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == 20  # both parts, merged by time
    head = yaml.safe_load((out / "config.yaml").read_text())
    assert head["name"] == "test"
