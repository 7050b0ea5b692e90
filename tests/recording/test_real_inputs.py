"""Inputs real bags have (issues 13, 27), written here byte by byte or with rosbags: ROS 1 format
V1.2 as ROS's recorder laid it out (read, indexed and unindexed; converted by --salvage), shallow message definitions (a recorder that leaves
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
from vilam_viz.recording.topics import normalize_msgtype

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


V12_TYPES = {  # topic -> ROS 1 type, in the order the recorder first saw them
    IMAGE_TOPIC: "sensor_msgs/CompressedImage",
    "/husky_velocity_controller/odom": "nav_msgs/Odometry",
    "/cmd_vel": "geometry_msgs/Twist",
    "/joy_teleop/cmd_vel": "geometry_msgs/Twist",  # no definition record of its own
}
SHARED_DEF = "/joy_teleop/cmd_vel"
ODOM, TWIST = "nav_msgs/msg/Odometry", "geometry_msgs/msg/Twist"
MS = 10**6


def _v12_messages() -> list[tuple[str, int, bytes]]:
    """(topic, log time, serialized ROS 1 message) in arrival order: a camera at 5 Hz, odometry
    at 20 Hz and two Twist topics at 10 Hz, over 1.2 s."""
    from tests.recording.direct import Msgs

    m = Msgs(ros1=True)
    T = m.T
    out: list[tuple[str, int, bytes]] = []
    for k in range(24):  # every 50 ms
        t = T0 + k * 50 * MS
        odom = m.odom(t, 0.05 * k, 0.01 * k, 0.02 * k, 1.0, 0.4)
        out.append(("/husky_velocity_controller/odom", t + 3 * MS, m.ser(odom, ODOM)))
        if k % 2 == 0:
            out.append(("/cmd_vel", t + 5 * MS, m.ser(m.twist(0.5, 0.01 * k), TWIST)))
            out.append((SHARED_DEF, t + 6 * MS, m.ser(m.twist(0.4, -0.02 * k), TWIST)))
        if k % 4 == 0:
            img = np.zeros((48, 64, 3), np.uint8)
            img[:, :, 2], img[:, :, 0] = 200, 8 * k
            stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            msg = T[CIMG](
                header=T["std_msgs/msg/Header"](seq=k, stamp=stamp, frame_id="c"),
                format="jpeg",
                data=cv2.imencode(".jpg", img)[1].reshape(-1),
            )
            out.append((IMAGE_TOPIC, t + 9 * MS, m.ser(msg, CIMG)))
    return out


def _header(fields: dict[str, bytes]) -> bytes:
    return b"".join(
        struct.pack("<I", len(k) + 1 + len(v)) + k.encode() + b"=" + v for k, v in fields.items()
    )


def _file_header(index_pos: int) -> bytes:
    """The V1.2 file header record: op 0x03 and index_pos, its data padded with spaces so the
    header and data make 4096 bytes (ROS's FILE_HEADER_LENGTH)."""
    head = _header({"index_pos": struct.pack("<Q", index_pos), "op": b"\x03"})
    pad = 4096 - len(head)
    return struct.pack("<I", len(head)) + head + struct.pack("<I", pad) + b" " * pad


def _v12_bag(path: Path, indexed: bool = True) -> list[tuple[str, int, bytes]]:
    """A ROS 1 format V1.2 bag laid out as ROS's recorder (rosbag/rosrecord, 2009-10) wrote it:
    the line `#ROSRECORD V1.2`, the file header record (indexed bags; an unindexed one starts
    straight with a definition), per topic a definition record (op 0x01) before its first
    message, message records (op 0x02) with `sec`/`nsec`, and an index record (op 0x04) per
    topic pointing at each message's first record. Header fields in std::map (name) order.
    One topic has no definition record: it shares another topic's definition of its type."""
    msgs = _v12_messages()
    out = bytearray(b"#ROSRECORD V1.2\n")
    if indexed:
        out += _file_header(0)  # rewritten with index_pos on close, as the recorder did
    index: dict[str, list[bytes]] = {}
    for topic, t, payload in msgs:
        typ = V12_TYPES[topic]
        msgdef, md5 = TS1.generate_msgdef(normalize_msgtype(typ))
        sec, nsec = struct.pack("<I", t // 10**9), struct.pack("<I", t % 10**9)
        index.setdefault(topic, []).append(sec + nsec + struct.pack("<Q", len(out)))
        if len(index[topic]) == 1 and topic != SHARED_DEF:
            fields = {"def": msgdef.encode(), "md5": md5.encode(), "op": b"\x01"}
            out += _record({**fields, "topic": topic.encode(), "type": typ.encode()}, b"")
        fields = {"md5": md5.encode(), "nsec": nsec, "op": b"\x02", "sec": sec}
        out += _record({**fields, "topic": topic.encode(), "type": typ.encode()}, payload)
    if indexed:
        index_pos = len(out)
        for topic in sorted(index):
            fields = {"count": struct.pack("<I", len(index[topic])), "op": b"\x04"}
            fields |= {"topic": topic.encode(), "type": V12_TYPES[topic].encode()}
            out += _record({**fields, "ver": struct.pack("<I", 0)}, b"".join(index[topic]))
        at = len(b"#ROSRECORD V1.2\n")
        out[at : at + 4104] = _file_header(index_pos)
    path.write_bytes(bytes(out))
    return msgs


@pytest.mark.parametrize("indexed", [True, False], ids=["indexed", "unindexed"])
def test_ros1_v12_as_ros_wrote_it_is_read(tmp_path: Path, indexed: bool, cli) -> None:  # type: ignore[no-untyped-def]
    old = tmp_path / "old.bag"
    written = _v12_bag(old, indexed)
    data = old.read_bytes()
    assert data[:16] == b"#ROSRECORD V1.2\n"
    (hlen,) = struct.unpack_from("<I", data, 16)
    assert (b"op=\x03" in data[20 : 20 + hlen]) is indexed  # the first record: the file header?
    with open_recording(old, CFG) as rec:
        src = rec.source
        assert rec.info.format.startswith("ros1 bag format V1.2")
        assert rec.info.path == old and src.paths == [old]
        assert {t: m.msgtype for t, m in src.topics.items()} == {
            t: normalize_msgtype(v) for t, v in V12_TYPES.items()
        }
        assert all(m.decodable for m in src.topics.values())
        kind = "indexed" if indexed else "unindexed"
        assert rec.info.notes[0].startswith(f"ROS 1 format V1.2 ({kind}): read through")
        assert not rec.info.problems, rec.info.problems
        for topic in V12_TYPES:  # every message, byte for byte, at its log time
            want = [(t, p) for tp, t, p in written if tp == topic]
            assert [(t, bytes(raw)) for _, t, raw in src.messages([topic])] == want
        shared = [src.decoder(SHARED_DEF)(raw) for _, _, raw in src.messages([SHARED_DEF])]
        assert [(x.linear.x, x.angular.z) for x in shared] == [
            (0.4, -0.02 * k) for k in range(0, 24, 2)
        ]
        frames = list(rec.frames())
        copy_dir = src._tmpdir
        assert copy_dir is not None and copy_dir.is_dir()
    assert not copy_dir.exists()  # the 2.0 copy is removed on close
    images = [t for tp, t, _ in written if tp == IMAGE_TOPIC]
    assert [f.stamp_ns for f in frames] == [t - 9 * MS for t in images]  # header stamps
    poses = [(round(f.pose.x, 6), round(f.pose.yaw, 6)) for f in frames if f.pose is not None]
    assert poses == [(round(0.05 * k, 6), round(0.02 * k, 6)) for k in range(0, 24, 4)]
    for i, f in enumerate(frames):  # the pixels written (BGR red 200, blue 8k), within JPEG's loss
        r, _g, b = (int(x) for x in f.image.rgb()[24, 32])
        assert abs(r - 200) <= 6 and abs(b - 32 * i) <= 6, (i, r, b)
    cam = ("--set", "recording.camera.width=64", "--set", "recording.camera.height=48")
    r = cli("inspect", str(old), "--verify", *cam)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "format:    ros1 bag format V1.2" in r.stdout and "problems: none found" in r.stdout
    assert "verify: OK" in r.stdout
    r = cli("inspect", str(old), "--salvage", str(tmp_path / "new.bag"))
    assert r.returncode == 0, r.stderr
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("salvage:")]
    claim = f"its index lists {len(written)}" if indexed else "unindexed"
    assert line == (
        f"salvage: converted ROS 1 format V1.2 to 2.0: recovered {len(written)} messages into "
        f"{tmp_path / 'new.bag'} ({claim})"
    )
    with Reader1(tmp_path / "new.bag") as rd:
        got = sorted((c.topic, t, bytes(raw)) for c, t, raw in rd.messages())
    assert got == sorted(written)


def test_ros1_v12_cut_or_with_a_wrong_index_is_named(tmp_path: Path) -> None:
    old = tmp_path / "old.bag"
    written = _v12_bag(old, indexed=True)
    data = old.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError) as err:
        open_recording(cut)
    text = str(err.value)
    assert text.startswith(f"{cut}: truncated or damaged file (ROS 1 format V1.2: the file ends")
    assert f"vilam-viz inspect {cut} --salvage OUT" in text and "\n" not in text
    result = salvage(cut, tmp_path / "cut_fixed.bag")
    assert 0 < result.recovered < len(written) and result.claimed is None
    # an index whose count disagrees with the records: listed as a problem, the bag still read
    at = data.rindex(b"count=")
    n = struct.unpack_from("<I", data, at + 6)[0]
    wrong = tmp_path / "wrong.bag"
    wrong.write_bytes(data[: at + 6] + struct.pack("<I", n + 2) + data[at + 10 :])
    with open_recording(wrong, CFG) as rec:
        (p,) = rec.info.problems
    assert p == f"{SHARED_DEF}: the V1.2 index lists {n + 2} messages, the file holds {n}"


def test_ros1_v11_and_unknown_versions_are_refused_in_words(tmp_path: Path) -> None:
    for line in (b"#ROSRECORD V1.1", b"#ROSBAG V1.2", b"#ROSBAG V1.3"):  # V1.2 is #ROSRECORD
        p = tmp_path / "x.bag"
        p.write_bytes(line + b"\n" + b"\0" * 64)
        with pytest.raises(RecordingError) as err:
            open_recording(p)
        text = str(err.value)
        assert text.startswith(f"{p}: ROS 1 bag version line {line.decode()!r} is not read")
        assert "'#ROSRECORD V1.2', as ROS wrote them" in text and "\n" not in text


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


# -- /tf from before tf2: tf/tfMessage and tf2_msgs/TFMessage on one topic (issue 27) ------------

TF2, TF1 = "tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"


def _mixed_tf_bag(path: Path) -> list[tuple[int, str, float]]:
    """A ROS 1 bag whose /tf carries both the old tf/tfMessage (a node built before tf2) and
    tf2_msgs/TFMessage connections, each with its own definition, plus a topic mixing two
    types of different layouts. Returns (log time, child frame, x) of every /tf message."""
    from vilam_viz.recording.sources import default_typestore

    ts = default_typestore(True)
    T = ts.types
    msgdef, md5 = ts.generate_msgdef(TF2)  # the same text and md5 for tf/tfMessage
    written = []
    with Writer1(path) as w:
        new = w.add_connection("/tf", TF2, msgdef=msgdef, md5sum=md5, callerid="/robot_state")
        old = w.add_connection("/tf", TF1, msgdef=msgdef, md5sum=md5, callerid="/old_driver")
        s1 = w.add_connection("/status", "std_msgs/msg/String", typestore=TS1)
        s2 = w.add_connection("/status", "std_msgs/msg/Float64", typestore=TS1)
        for k in range(10):
            t = T0 + k * 10**8
            child = "base_link" if k % 2 else "laser"
            tf = T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](
                    seq=k,
                    stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                    frame_id="odom",
                ),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=0.1 * k, y=0.0, z=0.0),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )
            raw = bytes(ts.serialize_ros1(T[TF2](transforms=[tf]), TF2))
            w.write(old if k % 2 else new, t, raw)
            written.append((t, child, 0.1 * k))
            w.write(
                s1,
                t,
                bytes(
                    TS1.serialize_ros1(
                        TS1.types["std_msgs/msg/String"](data="ok"), "std_msgs/msg/String"
                    )
                ),
            )
            w.write(
                s2,
                t,
                bytes(
                    TS1.serialize_ros1(
                        TS1.types["std_msgs/msg/Float64"](data=1.5), "std_msgs/msg/Float64"
                    )
                ),
            )
    return written


@pytest.mark.parametrize("container", ["bag", "ros1-mcap"])
def test_tf_mixing_tf_and_tf2_connections_is_read(tmp_path: Path, container: str) -> None:
    from tests.recording.direct import bag_to_ros1_mcap

    path = tmp_path / "old_tf.bag"
    written = _mixed_tf_bag(path)
    if container == "ros1-mcap":
        bag_to_ros1_mcap(path, tmp_path / "old_tf.mcap")
        path = tmp_path / "old_tf.mcap"
    with open_recording(path) as rec:
        src = rec.source
        meta = src.topics["/tf"]
        assert meta.decodable and meta.msgtype == TF2 and meta.count == 10
        dec = src.decoder("/tf")
        got = []
        for _, t, raw in src.messages(["/tf"]):
            (tf,) = dec(raw).transforms
            got.append((t, tf.child_frame_id, round(tf.transform.translation.x, 9)))
        assert got == [(t, c, round(x, 9)) for t, c, x in written]
        report = inspect_recording(rec, do_verify=True)
    word = "connections" if container == "bag" else "channels"
    assert f"/tf: {word} of {TF1} (5) and {TF2} (5), one wire layout: all read as {TF2}" in (
        report.notes
    )
    assert not [p for p in report.problems if p.startswith("/tf")], report.problems
    # a topic mixing two different layouts is still named, now with why
    (status,) = [p for p in report.problems if p.startswith("/status")]
    assert status.startswith("/status: no usable message definition for mixed:")
    if container == "bag":
        assert status.endswith("(its connections carry types of different layouts)")
