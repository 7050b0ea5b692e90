"""Inputs real bags have (issue 13), written here byte by byte or with rosbags: ROS 1 format 1.2
(refused in words, converted by --salvage), shallow message definitions (a recorder that leaves
out the `MSG:` sections), a broken index whose salvaged copy must open, connection records only
in the index, and rosbag2 service-event topics (skipped with a note, the bag still read)."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from vilam_viz.errors import RecordingError
from vilam_viz.recording import RecordingConfig, open_recording
from vilam_viz.recording.report import format_report, inspect_recording
from vilam_viz.recording.salvage import salvage

IMAGE_TOPIC = "/camera/color/image_raw/compressed"
CIMG = "sensor_msgs/msg/CompressedImage"
T0 = 1_600_000_000 * 10**9
CFG = RecordingConfig.model_validate({"camera": {"width": 64, "height": 48, "fx": 50, "fy": 50}})
TS1 = get_typestore(Stores.ROS1_NOETIC)


def _jpeg_msg(k: int) -> bytes:
    T = TS1.types
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :, 2], img[:, :, 0] = 200, 4 * k
    data = cv2.imencode(".jpg", img)[1].reshape(-1)
    stamp = T["builtin_interfaces/msg/Time"](sec=T0 // 10**9 + k, nanosec=0)
    msg = T[CIMG](
        header=T["std_msgs/msg/Header"](seq=k, stamp=stamp, frame_id="c"), format="jpeg", data=data
    )
    return bytes(TS1.serialize_ros1(msg, CIMG))


def _record(fields: dict[str, bytes], data: bytes) -> bytes:
    head = b"".join(
        struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in fields.items()
    )
    return struct.pack("<I", len(head)) + head + struct.pack("<I", len(data)) + data


def _v12_bag(path: Path, n: int = 4) -> list[bytes]:
    """A ROS 1 format 1.2 bag as pre-2010 rosbag wrote it: file header, then per topic a
    definition record before its first message, then plain message records."""
    msgdef, md5 = TS1.generate_msgdef(CIMG)
    out = [b"#ROSBAG V1.2\n", _record({"op": b"\x03", "index_pos": struct.pack("<Q", 0)}, b"")]
    common = {
        "topic": IMAGE_TOPIC.encode(),
        "md5": md5.encode(),
        "type": b"sensor_msgs/CompressedImage",
    }
    out.append(_record({"op": b"\x01", **common, "def": msgdef.encode()}, b""))
    payloads = [_jpeg_msg(k) for k in range(n)]
    for k, payload in enumerate(payloads):
        t = struct.pack("<II", T0 // 10**9 + k, 0)
        out.append(_record({"op": b"\x02", **common, "time": t}, payload))
    path.write_bytes(b"".join(out))
    return payloads


def test_ros1_v12_is_refused_in_words_and_converted_by_salvage(tmp_path: Path, cli) -> None:  # type: ignore[no-untyped-def]
    old = tmp_path / "old.bag"
    payloads = _v12_bag(old)
    with pytest.raises(RecordingError) as err:
        open_recording(old)
    text = str(err.value)
    assert text.startswith(f"{old}: ROS 1 bag format V1.2 (written by ROS before 2010)")
    assert "only format V2.0 is read" in text and "--salvage NEW.bag" in text and "\n" not in text
    r = cli("inspect", str(old), "--salvage", str(tmp_path / "new.bag"))
    assert r.returncode == 0, r.stderr
    assert "recovered 4 messages" in r.stdout and IMAGE_TOPIC in r.stdout
    with Reader1(tmp_path / "new.bag") as rd:
        assert [bytes(raw) for _, _, raw in rd.messages()] == payloads  # byte for byte
    with open_recording(tmp_path / "new.bag", CFG) as rec:
        frames = list(rec.frames())
    assert [f.stamp_ns for f in frames] == [T0 + k * 10**9 for k in range(4)]


def _shallow_bag(path: Path, n: int = 5) -> None:
    """A ROS 1 bag whose message_definition names std_msgs/Header but leaves out its section."""
    full, md5 = TS1.generate_msgdef(CIMG)
    top = full.split("=" * 80)[0]
    with Writer1(path) as w:
        c = w.add_connection(IMAGE_TOPIC, CIMG, msgdef=top, md5sum=md5)
        for k in range(n):
            w.write(c, T0 + k * 10**9, _jpeg_msg(k))


def test_shallow_definitions_open_and_salvage_writes_complete_ones(tmp_path: Path) -> None:
    bag = tmp_path / "shallow.bag"
    _shallow_bag(bag)
    with open_recording(bag, CFG) as rec:  # was: "Type 'std_msgs/msg/Header' is unknown"
        assert len(list(rec.frames())) == 5
    # the same bag with its index lost, as a crashed recorder leaves it
    raw = bytearray(bag.read_bytes())
    at = raw.index(b"index_pos=") + 10
    raw[at : at + 8] = struct.pack("<Q", 0)
    broken = tmp_path / "broken.bag"
    broken.write_bytes(bytes(raw))
    with pytest.raises(RecordingError, match="--salvage"):
        open_recording(broken)
    result = salvage(broken, tmp_path / "fixed.bag")
    assert result.recovered == 5
    with Reader1(tmp_path / "fixed.bag") as rd:
        (conn,) = rd.connections
        assert "MSG: std_msgs/Header" in conn.msgdef.data  # self-contained: opens with any reader
        assert conn.digest == TS1.generate_msgdef(CIMG)[1]
    with open_recording(tmp_path / "fixed.bag", CFG) as rec:
        assert len(list(rec.frames())) == 5 and not rec.info.problems


def test_salvage_keeps_messages_whose_connection_is_only_in_the_index(tmp_path: Path) -> None:
    """A chunk whose connection record is damaged: the index's copy of the record is used."""
    bag = tmp_path / "b.bag"
    _shallow_bag(bag, 3)
    raw = bytearray(bag.read_bytes())
    first = raw.index(b"op=\x07")  # the connection record inside the (uncompressed) chunk
    raw[first : first + 4] = b"op=\x09"  # now unrecognised: the copy in the index stays
    (tmp_path / "c.bag").write_bytes(bytes(raw))
    result = salvage(tmp_path / "c.bag", tmp_path / "c_fixed.bag")
    assert result.recovered == 3 and "connection record was lost" not in result.stopped
    with open_recording(tmp_path / "c_fixed.bag", CFG) as rec:
        assert len(list(rec.frames())) == 3


SERVICE_EVENT_DEF = """service_msgs/ServiceEventInfo info
AddTwoInts_Request[<=1] request
AddTwoInts_Response[<=1] response
================================================================================
MSG: service_msgs/ServiceEventInfo
uint8 REQUEST_SENT = 0
uint8 event_type
builtin_interfaces/Time stamp
char[16] client_gid
int64 sequence_number
================================================================================
MSG: example_interfaces/AddTwoInts_Request
int64 a
int64 b
================================================================================
MSG: example_interfaces/AddTwoInts_Response
int64 sum
"""


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_service_event_topics_are_skipped_with_a_note(
    tmp_path: Path, storage: StoragePlugin
) -> None:
    ts2 = get_typestore(Stores.ROS2_HUMBLE)
    T = ts2.types
    path = tmp_path / "jazzy"
    with Writer2(path, version=9, storage_plugin=storage) as w:
        ev = w.add_connection(
            "/add_two_ints/_service_event",
            "example_interfaces/srv/AddTwoInts_Event",
            msgdef=SERVICE_EVENT_DEF,
            rihs01="RIHS01_" + "0" * 64,
        )
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts2)
        for k in range(3):
            t = T0 + k * 10**8
            w.write(ev, t, b"\x00\x01\x00\x00" + b"\x00" * 60)
            msg = T["nav_msgs/msg/Odometry"](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                    frame_id="odom",
                ),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=float(k), y=0.0, z=0.0),
                        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                    covariance=np.zeros(36),
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=T["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0),
                        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    ),
                    covariance=np.zeros(36),
                ),
            )
            w.write(odom, t, bytes(ts2.serialize_cdr(msg, "nav_msgs/msg/Odometry")))
    with open_recording(path) as rec:  # was: refused whole, with a type error
        assert rec.info.roles["odometry"].topic == "/odom"
        assert rec.info.notes == [
            "/add_two_ints/_service_event: service-event topic "
            "(example_interfaces/srv/AddTwoInts_Event); skipped"
        ]
        report = inspect_recording(rec, do_verify=True)
    assert report.verify_ok, report.problems
    text = format_report(report)
    assert "service-event topic" in text and text.count("\n") < 40
    shutil.rmtree(path)


def test_a_contradictory_index_gives_the_salvage_hint_and_the_copy_opens(tmp_path: Path) -> None:
    """rosbags asserts (a bare AssertionError) when a chunk's index record disagrees with itself."""
    from tests.recording.direct import husky_ros1

    w = husky_ros1(tmp_path / "h.bag", seconds=0.5)
    raw = bytearray(w.path.read_bytes())
    at = raw.index(b"count=", raw.index(b"op=\x04") - 60) + 6  # the first index-data record
    raw[at : at + 4] = struct.pack("<I", struct.unpack("<I", raw[at : at + 4])[0] + 1)
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(raw))
    with pytest.raises(RecordingError) as err:
        open_recording(bad)
    assert str(err.value).startswith(f"{bad}: ") and "AssertionError" not in str(err.value)
    assert f"vilam-viz inspect {bad} --salvage OUT" in str(err.value)
    result = salvage(bad, tmp_path / "fixed.bag")
    assert result.recovered == result.claimed
    with open_recording(tmp_path / "fixed.bag") as rec:
        assert len(list(rec.frames())) == len(w.image_times)
