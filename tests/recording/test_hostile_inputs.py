"""Hostile recordings (issue 17): an empty JPEG and a ground-truth record with a flipped byte
stop the Frame stream with a RecordingError naming file, topic and time; `inspect` reports
time going backwards, data past the index and impossible lengths under `problems:`."""

from __future__ import annotations

import contextlib
import re
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tests.recording.mutate import (
    GROUND_TRUTH_TOPIC,
    IMAGE_TOPIC,
    ODOM_TOPIC,
    append_chunk_after_index,
    chunk_size_field,
    empty_image_at,
    flip_gt_key_at,
    huge_length,
    huge_message_length,
    odom_back_in_time,
    rewrite_bag,
)
from tests.recording.synth import make_frames
from vilam_viz.errors import RecordingError
from vilam_viz.groundtruth import GroundTruth, GroundTruthError, ObstacleGT, PersonGT
from vilam_viz.recording import open_recording, write_frames
from vilam_viz.recording.damage import structure_problems
from vilam_viz.recording.reader import Recording
from vilam_viz.recording.report import format_report, inspect_recording


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("hostile")
    return write_frames(d / "good.bag", list(make_frames(30)), chunk_bytes=20_000)


def _problems(path: Path) -> list[str]:
    with Recording(path) as rec:
        return inspect_recording(rec).problems


def _log_time_of(path: Path, topic: str, index: int) -> int:
    with open_recording(path) as rec:
        times = [t for tp, t, _ in rec.source.messages([topic]) if tp == topic]
    return times[index]


def test_the_clean_bag_has_no_problems(bag: Path) -> None:
    assert _problems(bag) == []
    with open_recording(bag) as rec:
        assert len(list(rec.frames())) == 30


def test_empty_jpeg_names_file_topic_and_time(bag: Path, tmp_path: Path) -> None:
    bad = rewrite_bag(bag, tmp_path / "empty_jpeg.bag", empty_image_at(12))
    t = _log_time_of(bad, IMAGE_TOPIC, 12)
    with open_recording(bad) as rec, pytest.raises(RecordingError) as info:
        for frame in rec.frames():
            frame.image.rgb()
    msg = str(info.value)
    assert str(bad) in msg and IMAGE_TOPIC in msg and str(t) in msg, msg
    assert "\n" not in msg


@pytest.mark.parametrize("key", ['"radius"', '"people"', '"stamp_ns"', '"state"'])
def test_flipped_byte_in_a_ground_truth_key_is_a_recording_error(
    bag: Path, tmp_path: Path, key: str
) -> None:
    bad = rewrite_bag(bag, tmp_path / "gt.bag", flip_gt_key_at(7, key))
    t = _log_time_of(bad, GROUND_TRUTH_TOPIC, 7)
    with open_recording(bad) as rec, pytest.raises(RecordingError) as info:
        list(rec.frames())
    msg = str(info.value)
    assert str(bad) in msg and GROUND_TRUTH_TOPIC in msg and str(t) in msg, msg
    assert "damaged keys" in msg


def test_ground_truth_any_flipped_byte_parses_or_raises_ground_truth_error() -> None:
    gt = GroundTruth(5, "s", (0.0, 1.0, 0.5), (1.0, 0.0), None, [PersonGT(1, 1.0, 2.0, 0, 0, 0.3)])
    text = gt.to_json()
    assert GroundTruth.from_json(text) == gt
    # every letter of every key, case flipped (still valid JSON): always caught
    key_letters = [
        m.start(1) + k
        for m in re.finditer(r'"([a-z_]+)":', text)
        for k in range(len(m.group(1)))
        if m.group(1)[k] != "_"
    ]
    assert len(key_letters) > 40
    for i in key_letters:
        with pytest.raises(GroundTruthError, match="damaged keys"):
            GroundTruth.from_json(text[:i] + text[i].upper() + text[i + 1 :])
    # any bit of any byte: a parsed record or a GroundTruthError, never another exception
    raw = text.encode()
    for i in range(len(raw)):
        for bit in range(8):
            flipped = raw[:i] + bytes([raw[i] ^ (1 << bit)]) + raw[i + 1 :]
            with contextlib.suppress(GroundTruthError):
                GroundTruth.from_json(flipped.decode("utf-8", "replace"))


def test_repeated_obstacles_are_checked_again_once_they_change() -> None:
    """A recording's obstacles repeat in every record and an equal list reuses the last parse;
    a record whose obstacles differ (a damaged corner, key or kind) is checked in full, also
    right after an intact one."""
    fence = ObstacleGT(3, "fence", [(0.0, 0.0), (4.0, 0.0), (4.0, 0.1)], 1.2)
    curb = ObstacleGT(4, "curb", [(1.0, -1.0), (2.0, -1.0), (2.0, -0.9), (1.0, -0.9)], 0.1)
    gt = GroundTruth(5, "s", (0.0, 1.0, 0.5), (1.0, 0.0), None, [], [fence, curb])
    text = gt.to_json()
    first, again = GroundTruth.from_json(text), GroundTruth.from_json(text)
    assert first == again == gt and first.obstacles is not again.obstacles
    again.obstacles.pop()  # each record owns its list
    assert GroundTruth.from_json(text).obstacles == [fence, curb]
    damaged = {
        '"height":1.2': '"height":"x"',
        '"kind":"curb"': '"kind":"cub"',
        '"polygon"': '"polygoN"',
        "[4.0,0.1]": "[4.0]",
    }
    for old, new in damaged.items():
        assert old in text
        GroundTruth.from_json(text)  # the intact record parsed last
        with pytest.raises(GroundTruthError, match="obstacles"):
            GroundTruth.from_json(text.replace(old, new))
    moved = GroundTruth.from_json(text.replace("[4.0,0.1]", "[4.0,0.2]"))
    assert moved.obstacles[0].polygon[2] == (4.0, 0.2)


def test_inspect_reports_odometry_going_back_in_time(bag: Path, tmp_path: Path) -> None:
    bad = rewrite_bag(bag, tmp_path / "back.bag", odom_back_in_time(20, 5.0))
    probs = _problems(bad)
    back = [p for p in probs if ODOM_TOPIC in p and re.search(r"goes back 4\.9\d s", p)]
    assert back and "header time" in back[0] and "not monotonic" in back[0], probs


def test_inspect_reports_a_chunk_appended_after_the_index(bag: Path, tmp_path: Path) -> None:
    bad = tmp_path / "appended.bag"
    bad.write_bytes(append_chunk_after_index(bag.read_bytes()))
    probs = _problems(bad)
    assert any("data past the index" in p and "after the index" in p for p in probs), probs
    with Recording(bad) as rec:
        assert "problems:\n  data past the index" in format_report(inspect_recording(rec))


@pytest.mark.parametrize("where", ["chunk", "message"])
def test_an_impossible_length_field_is_named(
    bag: Path, tmp_path: Path, cli: Callable[..., subprocess.CompletedProcess[str]], where: str
) -> None:
    data = bag.read_bytes()
    bad = tmp_path / f"huge_{where}.bag"
    bad.write_bytes(huge_length(data, 1) if where == "chunk" else huge_message_length(data, 1))
    r = cli("inspect", str(bad))
    assert "Traceback" not in r.stderr
    if r.returncode == 0:  # the readers got past it: it is listed under problems
        assert "impossible length" in r.stdout.split("problems:", 1)[1], r.stdout
    else:  # the readers stop on it: one line that says where the file is broken
        assert r.returncode == 2
        (line,) = r.stderr.strip().splitlines()
        assert str(bad) in line and "impossible length" in line and "4,294,967,295" in line


def test_verify_fails_on_damaged_ground_truth_and_data_past_the_index(
    bag: Path, tmp_path: Path
) -> None:
    gt_bad = rewrite_bag(bag, tmp_path / "gt.bag", flip_gt_key_at(20, '"radius"'))
    with Recording(gt_bad) as rec:
        report = inspect_recording(rec, do_verify=True)
    assert report.verify_ok is False
    assert any(GROUND_TRUTH_TOPIC in p and "1 messages do not decode" in p for p in report.problems)
    appended = tmp_path / "appended.bag"
    appended.write_bytes(append_chunk_after_index(bag.read_bytes()))
    with Recording(appended) as rec:
        report = inspect_recording(rec, do_verify=True)
    assert report.verify_ok is False
    with Recording(bag) as rec:
        assert inspect_recording(rec, do_verify=True).verify_ok is True


def test_mcap_structure_walk(tmp_path: Path) -> None:
    mcap = write_frames(tmp_path / "good.mcap", list(make_frames(30)), "ros2-mcap")
    assert structure_problems(mcap) == []
    data = mcap.read_bytes()
    # the first record after the magic (the header) claims 0xFFFFFFFFFFFF bytes
    bad = tmp_path / "huge.mcap"
    bad.write_bytes(data[:9] + (0xFFFFFFFFFFFF).to_bytes(8, "little") + data[17:])
    (p,) = structure_problems(bad)
    assert p.startswith("impossible length: the record at byte 8 (opcode 0x01)"), p
    # bytes after the closing magic
    tail = tmp_path / "tail.mcap"
    tail.write_bytes(data + b"appended")
    assert structure_problems(tail) == [
        "data past the end: 8 bytes after the closing magic; readers skip them"
    ]


# -- what inspect and --verify called fine (issue 27) ------------------------------------------


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_a_wrong_chunk_size_field_is_a_problem(tmp_path: Path, compression: str) -> None:
    """A chunk whose uncompressed-size field is 0xFFFFFFFF: rosbags reads on (it ignores the
    field), so inspect said "problems: none found"; ROS's own reader trusts it."""
    frames = list(make_frames(30))
    good = write_frames(tmp_path / "good.bag", frames, compression=compression, chunk_bytes=20_000)
    bad = tmp_path / "size.bag"
    bad.write_bytes(chunk_size_field(good.read_bytes(), 1))
    with Recording(good) as rec:
        assert inspect_recording(rec, do_verify=True).problems == []
    for deep in (False, True):
        with Recording(bad) as rec:
            report = inspect_recording(rec, do_verify=deep)
            text = format_report(report)
        found = [p for p in report.problems if "uncompressed" in p]
        if compression != "none" and not deep:  # compressed: checked by --verify (decompresses)
            assert found == [] and "problems: none found" in text
            continue
        (p,) = found
        assert p.startswith("size.bag: the chunk at byte ") and f"({compression}) claims" in p
        assert "claims 4,294,967,295 bytes uncompressed but holds " in p
        assert re.search(r"it carries messages on /\S+.* from t = \d+\.\d\d s to \d+\.\d\d s", p)
        assert IMAGE_TOPIC in p and "problems: none found" not in text
        if deep:
            assert report.verify_ok is False and "verify: PROBLEMS" in text


def _odom_jump_bag(path: Path, kind: str, jump_after: int = 200, n: int = 300) -> None:
    """Odometry at 50 Hz whose recorder clock jumps 5 s back after message `jump_after`: header
    stamp and log time both, as a clock reset does (images at 10 Hz beside it)."""
    from rosbags.rosbag2 import StoragePlugin

    from tests.recording.direct import Msgs, Out

    ros1 = kind == "ros1"
    m = Msgs(ros1=ros1)
    storage = None if ros1 else StoragePlugin[kind.upper()]
    t0 = 1_650_000_000 * 10**9
    with Out(path, m, storage) as w:
        for k in range(n):
            t = t0 + k * 20_000_000 - (5 * 10**9 if k >= jump_after else 0)
            w.put(ODOM_TOPIC, "nav_msgs/msg/Odometry", t + 10**6, m.odom(t, 0.01 * k, 0, 0, 0.5, 0))
            if k % 5 == 0:
                w.put(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", t + 10**6, m.jpeg(t, k % 200))
                info = m.camera_info(t, np.array([50.0, 0, 32, 0, 50.0, 24, 0, 0, 1]))
                w.put("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", t + 10**6, info)


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_odometry_whose_clock_jumps_back_is_a_problem(tmp_path: Path, kind: str) -> None:
    """Header stamp and log time both 5 s back after message 200: sorted by log time (what the
    readers yield) nothing goes back, so inspect said "problems: none found"."""
    path = tmp_path / ("jump.bag" if kind == "ros1" else "jump")
    _odom_jump_bag(path, kind)
    for deep in (False, True):
        with Recording(path) as rec:
            report = inspect_recording(rec, do_verify=deep)
        back = [p for p in report.problems if ODOM_TOPIC in p and "goes back" in p]
        (p,) = back
        name = "jump.bag" if kind == "ros1" else f"jump.{'db3' if kind == 'sqlite3' else 'mcap'}"
        # message 200 (1-based) at 3.98 s, the next one 5 s earlier than 4.00 s: the recording's
        # first time, t = 0
        assert p.startswith(f"{name}: {ODOM_TOPIC} (odometry): log time goes back 4.98 s"), p
        assert "after message 200 of 300 in recording order" in p
        assert "from t = 4.98 s to 0.00 s" in p and "1 time(s)" in p, p
        assert "problems: none found" not in format_report(report)
    clean = tmp_path / ("clean.bag" if kind == "ros1" else "clean")
    _odom_jump_bag(clean, kind, jump_after=10**6)
    with Recording(clean) as rec:
        assert inspect_recording(rec, do_verify=True).problems == []


def test_duration_text_picks_a_fitting_unit() -> None:
    from vilam_viz.recording.reader import duration_text

    assert duration_text(25_000_000) == "25.0 ms"
    assert duration_text(-999_000_000) == "-999.0 ms"
    assert duration_text(3_500_000_000) == "3.50 s"
    assert duration_text(600 * 10**9) == "10.0 min"
    assert duration_text(5 * 3600 * 10**9) == "5.0 h"
    assert duration_text(24794032646.9 * 10**6) == "287.0 days"  # issue 28's Spot bag


@pytest.mark.parametrize("offset_s", [24794032.6469, -300.0])
def test_a_large_stamp_offset_is_shown_in_its_unit_and_called_out(
    tmp_path: Path, offset_s: float
) -> None:
    """Header stamps consistently far from log time: inspect said "header stamps sane (log −
    stamp ≈ 24794032646.9 ms)" and listed no problem."""
    from tests.recording.direct import Msgs, Out

    m = Msgs(ros1=True)
    path = tmp_path / "offset.bag"
    t0 = 1_700_000_000 * 10**9
    lag = round(offset_s * 1e9)
    with Out(path, m) as w:
        for k in range(40):
            t = t0 + k * 10**8
            w.put(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", t, m.jpeg(t - lag, 10))
            w.put(ODOM_TOPIC, "nav_msgs/msg/Odometry", t + 10**6, m.odom(t, 0.1 * k, 0, 0, 1, 0))
    with Recording(path) as rec:
        clock = rec.info.clocks[IMAGE_TOPIC]
        report = inspect_recording(rec)
    text = format_report(report)
    unit = "287.0 days" if offset_s > 0 else "-5.0 min"
    assert clock.clock == "header" and clock.reason == (
        f"header stamps consistent but far from log time (log − stamp ≈ {unit})"
    )
    (p,) = [p for p in report.problems if p.startswith(IMAGE_TOPIC)]
    side = "behind" if offset_s > 0 else "ahead of"
    assert p.startswith(f"{IMAGE_TOPIC}: header stamps are {unit.lstrip('-')} {side} log time")
    assert "more than 1 s" in p and "not synchronised" in p
    assert (
        f"header time (header stamps consistent but far from log time (log − stamp ≈ {unit}))]"
        in text
    )
    assert "header stamps sane (log − stamp ≈ 1.0 ms)" in text  # odometry: 1 ms, as before
