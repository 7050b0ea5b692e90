"""Damaged and wrong inputs: each is one RecordingError naming the file and the problem; salvage
recovers the readable prefix (counts asserted) and never touches the original; --verify reports
metadata that disagrees with its storage."""

from __future__ import annotations

import hashlib
import re
import shutil
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Reader as Reader1

from tests.cli import inproc
from tests.recording.synth import make_frames
from vilam_viz.errors import RecordingError
from vilam_viz.recording import open_recording, write_frames
from vilam_viz.recording.report import inspect_recording
from vilam_viz.recording.salvage import salvage


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("good")
    frames = list(make_frames(150, size=(96, 128)))
    return {
        "bag": write_frames(d / "good.bag", frames),
        "mcap": write_frames(d / "good.mcap", frames, "ros2-mcap"),
        "db3": write_frames(d / "good.db3", frames, "ros2-sqlite3"),
    }


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with AnyReader([path]) as r:
        return [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]


def _assert_prefix(
    got: list[tuple[str, int, bytes]], original: list[tuple[str, int, bytes]]
) -> None:
    """got holds byte-identical copies of the earliest messages written, and nothing later.

    The writer writes in time order, so a file's readable prefix is a time prefix (messages of
    one frame share a time, hence <=)."""
    assert got and set(got) <= set(original)
    missing = [m for m in original if m not in set(got)]
    assert missing, "nothing was lost, so this was not a damaged file"
    assert max(m[1] for m in got) <= min(m[1] for m in missing)


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _write(p: Path, data: bytes) -> Path:
    p.write_bytes(data)
    return p


# -- one clear error per kind of damage ---------------------------------------------------------

DAMAGE = [
    ("missing", None, "no such file or folder"),
    ("empty.bag", b"", "empty file"),
    ("garbage.bag", b"\x00\x13garbage" * 500, "not a ROS 1 bag"),
    ("garbage.mcap", b"\x00\x13garbage" * 500, "not a mcap file"),
    ("garbage.db3", b"\x00\x13garbage" * 500, "not a db3 file"),
    ("notes.txt", b"hello", "unrecognised recording format"),
    (  # V1.2 as ROS wrote it is read (issue 27); these records are damaged
        "old.bag",
        b"#ROSRECORD V1.2\n" + b"\0" * 100,
        "truncated or damaged file (ROS 1 format V1.2: unrecognised record (op 0) at byte 24",
    ),
    ("made_up.bag", b"#ROSBAG V1.2\n" + b"\0" * 100, "version line '#ROSBAG V1.2' is not read"),
    ("packed.db3.zstd", b"\x28\xb5\x2f\xfd" + b"\0" * 64, "zstd-compressed storage file"),
]


@pytest.mark.parametrize(("name", "data", "message"), DAMAGE)
def test_bad_input_is_one_clear_error(
    tmp_path: Path, name: str, data: bytes | None, message: str
) -> None:
    p = tmp_path / name
    if data is not None:
        p.write_bytes(data)
    with pytest.raises(RecordingError) as err:
        open_recording(p)
    text = str(err.value)
    assert text.startswith(str(p)) and message in text and "\n" not in text


def test_truncated_and_unindexed(tmp_path: Path, good: dict[str, Path]) -> None:
    bag, mcap, db3 = good["bag"].read_bytes(), good["mcap"].read_bytes(), good["db3"].read_bytes()
    cases = {
        "cut.bag": (bag[: len(bag) // 2], r"truncated or damaged file .*--salvage OUT"),
        "unindexed.bag": (_unindex(bag), r"bag is not indexed .*--salvage OUT"),
        "cut.mcap": (
            mcap[: len(mcap) // 2],
            r"truncated or damaged file \(File end magic is invalid\.\)",
        ),
        "cut.db3": (db3[: len(db3) // 2], r"truncated or damaged file .*malformed"),
    }
    for name, (data, pattern) in cases.items():
        p = _write(tmp_path / name, data)
        with pytest.raises(RecordingError, match=pattern) as err:
            open_recording(p)
        assert str(err.value).startswith(str(p))


def _unindex(bag: bytes) -> bytes:
    """What a crashed recorder leaves: index_pos = 0 in the bag header."""
    i = bag.index(b"index_pos=") + len("index_pos=")
    return bag[:i] + b"\0" * 8 + bag[i + 8 :]


def test_garbage_mid_file_stops_with_a_recording_error(
    tmp_path: Path, good: dict[str, Path]
) -> None:
    data = bytearray(good["bag"].read_bytes())
    mid = len(data) // 2
    data[mid : mid + 4096] = b"\xab" * 4096
    p = _write(tmp_path / "mid.bag", bytes(data))
    with open_recording(p) as rec, pytest.raises(RecordingError) as err:
        for f in rec.frames():
            f.image.rgb()
    assert str(err.value).startswith(str(p))


def test_folders_without_or_with_bad_metadata(tmp_path: Path, good: dict[str, Path]) -> None:
    d = tmp_path / "loose"
    d.mkdir()
    shutil.copy(good["mcap"], d / "run_0.mcap")
    with pytest.raises(RecordingError, match=r"loose: folder has no metadata\.yaml.*run_0\.mcap"):
        open_recording(d)
    folder = write_frames(tmp_path / "dir", make_frames(3), "ros2-sqlite3")
    (folder / "dir.db3").unlink()
    with pytest.raises(
        RecordingError, match=r"dir: metadata\.yaml lists 1 of 1 storage files that do not exist"
    ):
        open_recording(folder)
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information: [unclosed", encoding="utf-8"
    )
    with pytest.raises(RecordingError, match=r"metadata\.yaml: unreadable rosbag2 metadata"):
        open_recording(folder)


def test_missing_required_topic(tmp_path: Path) -> None:
    from vilam_viz.recording import RecordingWriter
    from vilam_viz.types import Pose2D

    p = tmp_path / "noimage.bag"
    with RecordingWriter(p) as w:
        w.write_odometry(1, Pose2D(0, 0, 0))
    with open_recording(p) as rec:  # opening and describing work
        assert rec.info.roles["odometry"].topic == "/husky_velocity_controller/odom"
        with pytest.raises(
            RecordingError, match=r"noimage\.bag: no colour camera image \(image\) topic"
        ):
            rec.frames()


# -- salvage ------------------------------------------------------------------------------------


def test_salvage_unindexed_bag_recovers_everything(tmp_path: Path, good: dict[str, Path]) -> None:
    p = _write(tmp_path / "crashed.bag", _unindex(good["bag"].read_bytes()))
    before = _sha(p)
    res = salvage(p, tmp_path / "fixed.bag")
    assert _sha(p) == before  # the original is untouched
    original = _messages(good["bag"])
    assert res.recovered == len(original) and res.claimed is None
    assert _messages(tmp_path / "fixed.bag") == original
    with open_recording(tmp_path / "fixed.bag") as rec:
        assert sum(1 for _ in rec.frames()) == 150


@pytest.mark.parametrize("compression", [None, "lz4", "bz2"])
def test_salvage_truncated_bag_recovers_the_prefix(tmp_path: Path, compression: str | None) -> None:
    src = write_frames(
        tmp_path / "src.bag",
        make_frames(150, size=(96, 128)),
        compression=compression or "none",
        chunk_bytes=64 * 1024,  # several chunks
    )
    original = _messages(src)
    with Reader1(src) as r:
        chunk_ends = sorted((c.pos, sum(c.connection_counts.values())) for c in r.chunk_infos)
    data = src.read_bytes()
    cut = len(data) * 6 // 10
    p = _write(tmp_path / "cut.bag", data[:cut])
    res = salvage(p, tmp_path / "rescued.bag")
    whole_chunks = sum(
        n
        for i, (pos, n) in enumerate(chunk_ends)
        if i + 1 < len(chunk_ends) and chunk_ends[i + 1][0] <= cut
    )
    assert whole_chunks <= res.recovered < len(original)
    assert whole_chunks > 0
    got = _messages(tmp_path / "rescued.bag")
    assert len(got) == res.recovered
    _assert_prefix(got, original)
    assert sum(res.per_topic.values()) == res.recovered


def test_salvage_truncated_mcap_keeps_messages_of_the_cut_chunk(
    tmp_path: Path, good: dict[str, Path]
) -> None:
    data = good["mcap"].read_bytes()
    p = _write(tmp_path / "cut.mcap", data[: len(data) // 2])
    res = salvage(p, tmp_path / "rescued.mcap")
    original = _messages(good["mcap"])
    got = _messages(tmp_path / "rescued.mcap")
    assert 0 < res.recovered == len(got) < len(original)
    _assert_prefix(got, original)
    assert "ends inside the chunk" in res.stopped
    with open_recording(tmp_path / "rescued.mcap") as rec:
        assert sum(1 for _ in rec.frames()) > 0


def test_salvage_reports_what_an_intact_index_claims(tmp_path: Path, good: dict[str, Path]) -> None:
    data = bytearray(good["bag"].read_bytes())
    mid = len(data) // 2
    data[mid : mid + 2048] = b"\xab" * 2048
    p = _write(tmp_path / "mid.bag", bytes(data))
    res = salvage(p, tmp_path / "mid_fixed.bag")
    total = len(_messages(good["bag"]))
    assert res.claimed == total and 0 < res.recovered < total
    assert re.search(rf"recovered {res.recovered} messages .*claims {total}", res.summary())


def test_salvage_refuses_to_overwrite(tmp_path: Path, good: dict[str, Path]) -> None:
    p = tmp_path / "x.bag"
    shutil.copy(good["bag"], p)
    before = _sha(p)
    with pytest.raises(RecordingError, match="exists already"):
        salvage(p, p)
    with pytest.raises(RecordingError, match=r"writes a \.bag file"):
        salvage(p, tmp_path / "x.mcap")
    assert _sha(p) == before


# -- verify -------------------------------------------------------------------------------------


def _edit_metadata(folder: Path, old: str, new: str) -> None:
    meta = folder / "metadata.yaml"
    text = meta.read_text(encoding="utf-8")
    assert old in text
    meta.write_text(text.replace(old, new), encoding="utf-8")


@pytest.mark.parametrize("fmt", ["ros2-mcap", "ros2-sqlite3"])
def test_verify_catches_metadata_that_hides_messages(tmp_path: Path, fmt: str) -> None:
    folder = write_frames(tmp_path / "run", make_frames(5), fmt)  # type: ignore[arg-type]
    with open_recording(folder) as rec:
        assert inspect_recording(rec, do_verify=True).verify_ok is True
    _edit_metadata(folder, "/husky_velocity_controller/odom", "/odom_renamed")
    with open_recording(folder) as rec:
        report = inspect_recording(rec, do_verify=True)
    assert report.verify_ok is False
    text = " | ".join(report.problems)
    assert (
        "/husky_velocity_controller/odom: 5 messages in storage, but metadata.yaml does not list the topic"
        in text
    )
    assert "/odom_renamed: metadata.yaml claims 5 messages, storage has none" in text


def test_verify_catches_wrong_type_and_count(tmp_path: Path) -> None:
    folder = write_frames(tmp_path / "run", make_frames(5), "ros2-mcap")
    _edit_metadata(folder, "type: nav_msgs/msg/Odometry", "type: geometry_msgs/msg/Twist")
    with open_recording(folder) as rec:
        report = inspect_recording(rec, do_verify=True)
    assert any(
        "metadata.yaml says geometry_msgs/msg/Twist, storage holds nav_msgs/msg/Odometry (rosbags yields 0 of 5)"
        in p
        for p in report.problems
    )
    folder2 = write_frames(tmp_path / "run2", make_frames(5), "ros2-sqlite3")
    text = (folder2 / "metadata.yaml").read_text(encoding="utf-8")
    (folder2 / "metadata.yaml").write_text(
        text.replace("message_count: 5\n", "message_count: 50\n", 1), encoding="utf-8"
    )
    with open_recording(folder2) as rec:
        report = inspect_recording(rec, do_verify=True)
    assert report.verify_ok is False
    assert any("claims 50 messages, read 5" in p for p in report.problems)


# -- the CLI boundary ---------------------------------------------------------------------------


def test_cli_inspect_damaged_and_salvage(tmp_path: Path, good: dict[str, Path], cli) -> None:  # type: ignore[no-untyped-def]
    data = good["bag"].read_bytes()
    p = _write(tmp_path / "cut.bag", data[: len(data) // 2])
    r = cli("inspect", str(p))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vilam-viz: error: {p}: truncated")
    out = tmp_path / "saved.bag"
    r = cli("inspect", str(p), "--salvage", str(out), "--json")
    assert r.returncode == 0, r.stderr
    import json

    report = json.loads(r.stdout)
    assert report["salvage"]["recovered"] == len(_messages(out)) > 0
    assert report["roles"]["image"]["topic"] == "/camera/color/image_raw/compressed"
    r = cli("inspect", str(p), "--salvage", str(out))  # exists now: refused, nothing overwritten
    assert r.returncode == 2 and "exists already" in r.stderr


def test_cli_verify_exit_code(tmp_path: Path) -> None:
    """`vilam-viz inspect --verify` in-process (`tests.cli.inproc.run`): the exit codes and what
    they say are the point, not the process (the test above and tests/recording/test_real_inputs.py
    run `inspect` as a subprocess)."""
    folder = write_frames(tmp_path / "run", make_frames(4), "ros2-mcap")
    r = inproc.run("inspect", str(folder), "--verify")
    assert r.rc == 0 and "verify: OK" in r.out
    _edit_metadata(folder, "/front/scan", "/rear/scan")
    r = inproc.run("inspect", str(folder), "--verify")
    assert r.rc == 1 and "does not list the topic" in r.out
    r = inproc.run("inspect", str(folder), "--set", "command_stale_s=-1")
    assert r.rc == 2 and "command_stale_s" in r.err
