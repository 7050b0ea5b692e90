"""Every recording in ../shared/realbags (written by real ROS tools, several on real robots): each
opens and streams what it holds, or gives one clear RecordingError naming the file; none shows a
traceback. See that folder's MANIFEST.md for what each file is."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.cli.inproc import run
from tests.conftest import realbags_dir
from vilam_viz.errors import RecordingError
from vilam_viz.recording import open_recording
from vilam_viz.recording.report import inspect_recording

STORAGE = {".bag", ".mcap", ".db3", ".zstd"}


def _entries() -> list[str]:
    """Every storage file, every rosbag2 folder, and every folder of storage files without metadata."""
    root = realbags_dir()
    if not root.is_dir():
        return []
    out = set()
    for p in root.rglob("*"):
        if p.is_file() and p.suffix in STORAGE:
            out.add(p)
            if not (p.parent / "metadata.yaml").exists() and _only_storage(p.parent):
                out.add(p.parent)
        elif p.name == "metadata.yaml":
            out.add(p.parent)
    return sorted(str(p.relative_to(root)) for p in out)


def _only_storage(d: Path) -> bool:
    """A folder that looks like a rosbag2 recording missing its metadata.yaml (only storage files)."""
    return all(x.suffix in STORAGE for x in d.iterdir() if x.is_file())


# What a good reader does with each; anything not listed opens, has no colour camera, and
# every message in it reads and decodes as its index claims.
FRAMES = {
    "cv_image_transport/test/data/compressed.bag": ("/spot/camera/hand_color/image/cv", 1),
    "rosbag2.js/examples/sample.db3": ("/image/compressed", 1),
}
ERRORS = {
    "rosbag.js/fixtures/empty-file.bag": "empty file",
    "rosbag2/rosbag2_tests/resources/mcap/wrong_rmw_test": "unsupported serialization format",
    "rosbag2/rosbag2_tests/resources/reindex_test_bags/target_metadata/file_compression": "storage files that do not exist",
    "rosbag2/rosbag2_tests/resources/reindex_test_bags/target_metadata/message_compression": "storage files that do not exist",
}
ZSTD_FILE = "zstd-compressed storage file"


def test_realbags_folder_is_there(realbags: Path) -> None:
    """Fails under CI (VILAM_REQUIRE_REALBAGS) when the folder is missing; lists what is tested."""
    entries = _entries()
    assert len(entries) >= 60, entries
    assert "robot_localization/test/test1.bag" in entries


@pytest.mark.parametrize("entry", _entries())
def test_each_real_recording(realbags: Path, entry: str) -> None:
    path = realbags / entry
    expected_error = ERRORS.get(entry)
    if entry.endswith(".zstd"):
        expected_error = ZSTD_FILE
    elif path.is_dir() and not (path / "metadata.yaml").exists():
        expected_error = "folder has no metadata.yaml, so it is not a rosbag2 recording; "
    if expected_error:
        with pytest.raises(RecordingError) as err:
            open_recording(path)
        assert str(err.value).startswith(str(path)) and expected_error in str(err.value)
        assert "\n" not in str(err.value)
        return
    with open_recording(path) as rec:
        report = inspect_recording(rec, do_verify=True)
        assert report.verify is not None
        assert report.verify_ok, report.problems  # every message read, counts as claimed
        assert all(v.decode_errors == 0 for v in report.verify)
        if entry in FRAMES:
            topic, n = FRAMES[entry]
            assert rec.info.roles["image"].topic == topic
            frames = list(rec.frames())
            assert len(frames) == n
            rgb = frames[0].image.rgb()
            assert rgb.ndim == 3 and rgb.shape[2] == 3 and rgb.size > 0
        else:
            assert "image" not in rec.info.roles
            with pytest.raises(RecordingError, match=r"no colour camera image \(image\) topic"):
                rec.frames()


def test_what_the_real_robots_hold(realbags: Path) -> None:
    with open_recording(realbags / "robot_localization/test/test1.bag") as rec:  # real Husky
        assert rec.info.roles["odometry"].topic == "/husky_velocity_controller/odom"
        assert rec.info.roles["imu"].topic == "/imu/data"
        assert rec.info.topics["/husky_velocity_controller/odom"].count == 3952
        assert rec.info.topics["/imu/data"].count == 11865
    with open_recording(realbags / "cv_image_transport/test/data/compressed.bag") as rec:  # Spot
        rejected = rec.info.rejected
        assert "/spot/depth/frontleft/image/cv" in rejected
        assert "/spot/camera/hand_mono/image/cv" in rejected
        assert "mono8" in rejected["/spot/camera/frontleft/image/cv"]  # mono by its format
    with open_recording(realbags / "kapture/samples/t265/trimmed_locoffice.bag") as rec:  # T265
        assert rec.info.roles["odometry"].topic == "/camera/odom/sample"
        assert set(rec.info.rejected) == {
            "/camera/fisheye1/image_raw",
            "/camera/fisheye2/image_raw",
        }
    # per-message zstd without metadata.yaml: decompressed and decoded
    with open_recording(
        realbags
        / "rosbag2/rosbag2_tests/resources/reindex_test_bags/message_compression/message_compression_0.db3"
    ) as rec:
        report = inspect_recording(rec, do_verify=True)
        counts = {v.topic: (v.read, v.decode_errors) for v in report.verify or []}
        assert counts["/topic"] == (120, 0) and counts["/rosout"] == (260, 0)
    # a split rosbag2 (five files) reads as one
    with open_recording(realbags / "rosbag2/rosbag2_py/test/resources/mcap/wbag") as rec:
        assert rec.info.message_count == 6074


def test_cli_on_real_recordings(realbags: Path) -> None:
    """`vilam-viz inspect` on real recordings: what it prints, its JSON, one error line and exit
    code 2 for a bad one. In-process (`tests.cli.inproc.run`, the CLI's entry point: the output
    and exit code are the point; tests/recording/test_damaged.py runs inspect as a subprocess),
    sparing four interpreter start-ups."""
    r = run("inspect", str(realbags / "cv_image_transport/test/data/compressed.bag"))
    assert r.rc == 0 and "/spot/camera/hand_color/image/cv" in r.out
    r = run("inspect", "--json", str(realbags / "evo/test/data/nav2_turtlebot.mcap"))
    assert r.rc == 0, r.err
    data = json.loads(r.out)
    assert data["roles"]["odometry"]["topic"] == "/odom"
    assert {t["name"]: t["count"] for t in data["topics"]}["/odom"] == 2639
    for bad in (
        "rosbag.js/fixtures/empty-file.bag",
        "rosbag2/rosbag2_tests/resources/mcap/wrong_rmw_test",
    ):
        r = run("inspect", str(realbags / bad))
        assert r.rc == 2 and "Traceback" not in r.err
        lines = r.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"vilam-viz: error: {realbags / bad}")
