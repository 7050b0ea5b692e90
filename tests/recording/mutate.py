"""Damage for the hostile-input tests: message-level edits of a ROS 1 bag rewritten through
rosbags (empty images, corrupt ground truth, time going backwards) and byte-level mutations of
the file (bit flips, truncation, zeroed and duplicated chunks, huge length fields, data appended
after the index), all seeded so every failure can be replayed."""

from __future__ import annotations

import random
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1

from vilam_viz.groundtruth import GROUND_TRUTH_TOPIC

IMAGE_TOPIC = "/camera/color/image_raw/compressed"
ODOM_TOPIC = "/husky_velocity_controller/odom"
ROS1_MAGIC = b"#ROSBAG V2.0\n"

# edit(topic, log_ns, msg, typestore) -> (log_ns, msg) or None to drop the message; msg is
# the deserialized message, edited in place or replaced
Edit = Callable[[str, int, Any], tuple[int, Any] | None]


def rewrite_bag(src: Path, dst: Path, edit: Edit, chunk_bytes: int = 20_000) -> Path:
    """Copy `src` to `dst` message by message, passing each through `edit`."""
    with AnyReader([src]) as r:
        ts = r.typestore
        w = Writer1(dst)
        w.chunk_threshold = chunk_bytes
        with w:
            conns = {
                c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
                for c in r.connections
            }
            for c, t, raw in r.messages():
                msg = ts.deserialize_ros1(raw, c.msgtype)
                out = edit(c.topic, t, msg)
                if out is not None:
                    t2, msg2 = out
                    w.write(conns[c.id], t2, ts.serialize_ros1(msg2, c.msgtype))
    return dst


def empty_image_at(index: int) -> Edit:
    """The `index`-th image message gets no data at all (format still says jpeg)."""
    seen = [0]

    def edit(topic: str, t: int, msg: Any) -> tuple[int, Any]:
        if topic == IMAGE_TOPIC:
            if seen[0] == index:
                msg.data = msg.data[:0]
            seen[0] += 1
        return t, msg

    return edit


def flip_gt_key_at(index: int, key: str = '"radius"') -> Edit:
    """One byte flipped inside `key` of the `index`-th ground-truth record."""
    seen = [0]

    def edit(topic: str, t: int, msg: Any) -> tuple[int, Any]:
        if topic == GROUND_TRUTH_TOPIC:
            if seen[0] == index and key in msg.data:
                at = msg.data.index(key) + 2
                msg.data = msg.data[:at] + chr(ord(msg.data[at]) ^ 0x20) + msg.data[at + 1 :]
            seen[0] += 1
        return t, msg

    return edit


def odom_back_in_time(start: int, seconds: float = 5.0) -> Edit:
    """From the `start`-th odometry message on, header stamps jump `seconds` back."""
    seen = [0]
    back = round(seconds * 1e9)

    def edit(topic: str, t: int, msg: Any) -> tuple[int, Any]:
        if topic == ODOM_TOPIC:
            if seen[0] >= start:
                st = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec - back
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(st, 1_000_000_000)
            seen[0] += 1
        return t, msg

    return edit


def odom_clock_back(start: int, seconds: float = 5.0) -> Edit:
    """From the `start`-th odometry message on, header stamp and log time both `seconds` back
    (the recorder's clock reset)."""
    stamps = odom_back_in_time(start, seconds)
    seen = [0]
    back = round(seconds * 1e9)

    def edit(topic: str, t: int, msg: Any) -> tuple[int, Any]:
        if topic == ODOM_TOPIC:
            late = seen[0] >= start
            seen[0] += 1
            _t, msg = stamps(topic, t, msg) or (t, msg)
            return (t - back if late else t), msg
        return t, msg

    return edit


# -- byte-level: the file's records ---------------------------------------------------------


def ros1_records(data: bytes) -> list[tuple[int, int, int, int]]:
    """(position, op, header length, data length) of every top-level record of a ROS 1 bag."""
    out = []
    pos = len(ROS1_MAGIC)
    while pos + 8 <= len(data):
        (hlen,) = struct.unpack_from("<I", data, pos)
        header = data[pos + 4 : pos + 4 + hlen]
        at = header.find(b"op=")
        op = header[at + 3] if at >= 0 else -1
        (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
        out.append((pos, op, hlen, dlen))
        pos += 8 + hlen + dlen
    return out


def chunks(data: bytes) -> list[tuple[int, int]]:
    """(position, total record length) of every chunk record."""
    return [(p, 8 + h + d) for p, op, h, d in ros1_records(data) if op == 0x05]


def append_chunk_after_index(data: bytes, which: int = 0) -> bytes:
    """A copy of chunk `which` appended at the end of the file, after the index."""
    p, n = chunks(data)[which]
    return data + data[p : p + n]


def huge_length(data: bytes, which: int = 1) -> bytes:
    """The data length field of chunk `which` set to 0xFFFFFFFF."""
    p, _, h, _ = [r for r in ros1_records(data) if r[1] == 0x05][which]
    return data[: p + 4 + h] + b"\xff\xff\xff\xff" + data[p + 8 + h :]


def zero_chunk(data: bytes, which: int) -> bytes:
    p, n = chunks(data)[which]
    return data[:p] + bytes(n) + data[p + n :]


def duplicate_chunk(data: bytes, which: int) -> bytes:
    """Chunk `which` written twice in a row (the index still lists the first copy only)."""
    p, n = chunks(data)[which]
    return data[: p + n] + data[p : p + n] + data[p + n :]


def flip_bits(data: bytes, rng: random.Random, n: int, lo: int = 0, hi: int | None = None) -> bytes:
    """`n` random bits flipped between byte `lo` and `hi`."""
    b = bytearray(data)
    hi = len(b) if hi is None else hi
    for _ in range(n):
        i = rng.randrange(lo, hi)
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def header_regions(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of every top-level record's length fields and header."""
    return [(p, p + 8 + h) for p, _, h, _ in ros1_records(data)]


def huge_message_length(data: bytes, which: int = 1) -> bytes:
    """Inside (uncompressed) chunk `which`, the first message record's data length = 0xFFFFFFFF."""
    p, _, h, _ = [r for r in ros1_records(data) if r[1] == 0x05][which]
    inner = p + 8 + h  # the chunk's data: records of its own
    (ih,) = struct.unpack_from("<I", data, inner)
    at = inner + 4 + ih
    return data[:at] + b"\xff\xff\xff\xff" + data[at + 4 :]


def chunk_size_field(data: bytes, which: int = 1, value: int = 0xFFFFFFFF) -> bytes:
    """The uncompressed-size field (`size=`) in the header of chunk `which` set to `value`."""
    p, _, h, _ = [r for r in ros1_records(data) if r[1] == 0x05][which]
    at = data.index(b"size=", p + 4, p + 4 + h) + 5
    return data[:at] + struct.pack("<I", value) + data[at + 4 :]
