"""ROS 1 bags: format 2.0 read with rosbags (one or several files merged by time), format V1.2
through a 2.0 copy, the walk over a bag's records, and salvage of a cut or unindexed bag."""

# rosbags has no reindex (bags.md §4), so ROS 1 bags are salvaged record by record here: chunks
# are decompressed (none/bz2/lz4, a cut last chunk incrementally) and every complete message is
# rewritten with rosbags' Writer. The original is only ever opened for reading.

from __future__ import annotations

import bz2
import contextlib
import io
import shutil
import struct
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from vilam_viz.errors import RecordingError
from vilam_viz.recording.formats.anyreader import AnySource
from vilam_viz.recording.formats.base import (
    LIBRARY_ERRORS,
    MAX_LISTED,
    SALVAGE_HINT,
    RecordingFormat,
    RecordingOrder,
    SalvageResult,
    SalvageWork,
    Source,
    WriteTarget,
    check_exists,
    lz4_partial,
    sniff,
    to_recording_error,
    walk_file,
)
from vilam_viz.recording.formats.typestores import default_typestore, fill_missing, referenced
from vilam_viz.recording.topics import normalize_msgtype

MAGIC = b"#ROSBAG V2.0\n"
V12_MAGIC = b"#ROSRECORD V1.2\n"  # what ROS's recorder wrote before format 2.0 (2010)
MCAP_MAGIC = b"\x89MCAP0\r\n"  # an MCAP named .bag is the MCAP format's

OP_MSGDATA, OP_BAGHEADER, OP_IDXDATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
OP_V12_MSGDEF = 1  # format 1.2: the definition record before a topic's first message


# -- structure walk for `inspect`: what the index-driven readers never look at ----------------


def structure_problems(path: Path, deep: bool = False) -> list[str]:
    """Impossible record lengths, chunks the index does not list (data appended after the
    index), chunks whose uncompressed-size field is wrong, and trailing bytes, from a walk over
    every top-level record of a format 2.0 bag ([] for any other file).

    An uncompressed chunk's size field must equal its data length (checked always); a
    compressed chunk's is checked by decompressing it, only when `deep` (`inspect --verify`,
    which reads every message anyway)."""
    return walk_file(path, MAGIC, _walk, deep)


def _ros1_fields(header: bytes) -> dict[str, bytes] | None:
    """name=value fields of a ROS 1 record header; None when a field length is impossible."""
    fields: dict[str, bytes] = {}
    i = 0
    while i < len(header):
        if i + 4 > len(header):
            return None
        (n,) = struct.unpack_from("<I", header, i)
        i += 4
        if n > len(header) - i:
            return None
        name, sep, value = header[i : i + n].partition(b"=")
        if not sep:
            return None
        fields[name.decode("latin-1")] = value
        i += n
    return fields


@dataclass
class _Walked:
    """What the walk over a bag's top-level records has met so far."""

    problems: list[str] = field(default_factory=list)
    chunks: list[tuple[int, int]] = field(default_factory=list)  # (position, data length)
    listed: set[int] = field(default_factory=set)  # chunk positions the chunk infos give
    # wrong size fields: (pos, codec, claimed, real)
    sizes: list[tuple[int, str, int, int]] = field(default_factory=list)
    # chunk pos -> (start, end, connections)
    infos: dict[int, tuple[int, int, list[int]]] = field(default_factory=dict)
    topics: dict[int, str] = field(default_factory=dict)  # connection id -> topic
    index_pos: int = 0


def _walk(path: Path, f: BinaryIO, deep: bool = False) -> list[str]:
    """Every top-level record from the version line to the end (or to the first impossible
    length), then what the records say against each other: wrong chunk sizes, chunks the
    index does not list, index entries without a chunk."""
    size = path.stat().st_size
    seen = _Walked()
    pos = len(MAGIC)
    while pos < size:
        record = _record_at(f, pos, size)
        if isinstance(record, str):
            seen.problems.append(record)
            break
        fields, hlen, dlen = record
        _take_record(f, seen, pos, fields, hlen, dlen, deep)
        pos += 8 + hlen + dlen
    seen.problems += _size_problems(path, seen.sizes, seen.infos, seen.topics)
    if seen.index_pos == 0:  # unindexed: the reader says so and salvage recovers it
        return seen.problems
    return seen.problems + _index_problems(seen, size)


def _record_at(f: BinaryIO, pos: int, size: int) -> tuple[dict[str, bytes], int, int] | str:
    """(header fields, header length, data length) of the record at `pos`, the file left at
    its data; or the one problem that ends the walk there (stray bytes, an impossible length,
    a damaged header), as nothing after it can be located."""
    f.seek(pos)
    raw = f.read(4)
    if len(raw) < 4:
        return f"{size - pos} stray bytes at the end of the file (byte {pos})"
    (hlen,) = struct.unpack("<I", raw)
    if hlen > size - pos - 8:
        return (
            f"impossible length: the record at byte {pos} claims a {hlen:,}-byte header, "
            f"{size - pos - 4:,} bytes remain (the file is damaged from there)"
        )
    fields = _ros1_fields(f.read(hlen))
    (dlen,) = struct.unpack("<I", f.read(4))
    if fields is None or "op" not in fields:
        return f"the record at byte {pos} has a damaged header"
    if dlen > size - pos - 8 - hlen:
        return (
            f"impossible length: the record at byte {pos} claims {dlen:,} bytes of data, "
            f"{size - pos - 8 - hlen:,} bytes remain (the file is damaged from there)"
        )
    return fields, hlen, dlen


def _take_record(
    f: BinaryIO,
    seen: _Walked,
    pos: int,
    fields: dict[str, bytes],
    hlen: int,
    dlen: int,
    deep: bool,
) -> None:
    """Note what one record says into `seen`: the bag header's index position, a chunk (and
    its size field), a chunk info's chunk, times and connections, a connection's topic."""
    op = fields["op"][:1]
    if op == bytes([OP_BAGHEADER]) and len(fields.get("index_pos", b"")) == 8:
        (seen.index_pos,) = struct.unpack("<Q", fields["index_pos"])
    elif op == bytes([OP_CHUNK]):
        _take_chunk(f, seen, pos, fields, hlen, dlen, deep)
    elif op == bytes([OP_CHUNK_INFO]) and len(fields.get("chunk_pos", b"")) == 8:
        (cpos,) = struct.unpack("<Q", fields["chunk_pos"])
        seen.listed.add(cpos)
        span = [_ros1_time(fields.get(k, b"")) for k in ("start_time", "end_time")]
        data = f.read(dlen)
        conns = [struct.unpack_from("<I", data, i)[0] for i in range(0, len(data) - 7, 8)]
        seen.infos[cpos] = (span[0], span[1], conns)
    elif op == bytes([OP_CONNECTION]) and len(fields.get("conn", b"")) == 4:
        seen.topics[struct.unpack("<I", fields["conn"])[0]] = fields.get("topic", b"?").decode(
            "utf-8", "replace"
        )


def _take_chunk(
    f: BinaryIO,
    seen: _Walked,
    pos: int,
    fields: dict[str, bytes],
    hlen: int,
    dlen: int,
    deep: bool,
) -> None:
    """A chunk record: its place, a wrong uncompressed-size field (an uncompressed chunk's
    always, a compressed one's only when `deep` decompresses it), and the records inside an
    uncompressed chunk (until enough problems are listed)."""
    seen.chunks.append((pos, dlen))
    codec = fields.get("compression", b"none").decode("latin-1")
    claimed = fields.get("size", b"")
    claimed_n = struct.unpack("<I", claimed)[0] if len(claimed) == 4 else None
    if codec == "none" and claimed_n is not None and claimed_n != dlen:
        seen.sizes.append((pos, codec, claimed_n, dlen))
    elif deep and claimed_n is not None and codec in ("bz2", "lz4"):
        real = _decompressed_size(codec, f.read(dlen))
        if real is not None and real != claimed_n:
            seen.sizes.append((pos, codec, claimed_n, real))
        f.seek(pos + 8 + hlen)
    if codec == "none" and len(seen.problems) < 2 * MAX_LISTED:
        seen.problems += _ros1_chunk_records(f.read(dlen), pos + 8 + hlen)


def _index_problems(seen: _Walked, size: int) -> list[str]:
    """The index against the chunks found: an index past the end, chunks it does not list
    (data appended after it: readers skip their messages), entries where there is no chunk."""
    problems: list[str] = []
    index_pos = seen.index_pos
    if index_pos > size:
        problems.append(f"the bag header puts the index at byte {index_pos:,}, past the end")
    unlisted = [(p, n) for p, n in seen.chunks if p not in seen.listed]
    for p, n in unlisted[:MAX_LISTED]:
        where = "after the index" if p > index_pos else "not in the index"
        problems.append(
            f"data past the index: a chunk at byte {p:,} ({n:,} bytes) is {where}; "
            "readers skip its messages"
        )
    if len(unlisted) > MAX_LISTED:
        problems.append(f"{len(unlisted) - MAX_LISTED} more chunks are not in the index")
    missing = sorted(seen.listed - {p for p, _ in seen.chunks})
    if missing:
        problems.append(
            f"the index lists {len(missing)} chunk(s) where there is none "
            f"(first at byte {missing[0]:,})"
        )
    return problems


def _ros1_time(b: bytes) -> int:
    if len(b) != 8:
        return 0
    sec, nsec = struct.unpack("<II", b)
    return int(sec) * 1_000_000_000 + int(nsec)


def _decompressed_size(codec: str, data: bytes) -> int | None:
    """Length of a compressed chunk's data once decompressed (None: it does not decompress;
    the readers report that themselves)."""
    import bz2

    import lz4.frame

    try:
        return len(bz2.decompress(data) if codec == "bz2" else lz4.frame.decompress(data))
    except (OSError, ValueError, EOFError, RuntimeError):
        return None


def _size_problems(
    path: Path,
    sizes: list[tuple[int, str, int, int]],
    infos: dict[int, tuple[int, int, list[int]]],
    topics: dict[int, str],
) -> list[str]:
    """One line per chunk whose uncompressed-size field is wrong: file, byte, topics, times."""
    t0 = min((a for a, _b, _c in infos.values() if a), default=0)
    out = []
    for pos, codec, claimed, real in sizes[:MAX_LISTED]:
        info = infos.get(pos)
        if info is None:
            what = "messages the index does not describe"
        else:
            a, b, conns = info
            names = sorted({topics.get(c, f"connection {c}") for c in conns})
            what = (
                f"messages on {', '.join(names)} from t = {(a - t0) / 1e9:.2f} s to "
                f"{(b - t0) / 1e9:.2f} s"
            )
        out.append(
            f"{path.name}: the chunk at byte {pos:,} ({codec}) claims {claimed:,} bytes "
            f"uncompressed but holds {real:,}; it carries {what}; rosbags ignores this size "
            "field, readers that trust it (ROS's own rosbag) fail or over-allocate on this chunk"
        )
    if len(sizes) > MAX_LISTED:
        out.append(f"{len(sizes) - MAX_LISTED} more chunks have a wrong uncompressed size")
    return out


def _ros1_chunk_records(data: bytes, base: int) -> list[str]:
    """Impossible lengths among the records inside one uncompressed chunk."""
    pos = 0
    while pos < len(data):
        if pos + 4 > len(data):
            return [f"stray bytes at the end of the chunk data at byte {base:,}"]
        (hlen,) = struct.unpack_from("<I", data, pos)
        if hlen > len(data) - pos - 8:
            return [
                f"impossible length: a message record at byte {base + pos:,} claims a "
                f"{hlen:,}-byte header, {len(data) - pos - 4:,} bytes remain in its chunk"
            ]
        (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
        if dlen > len(data) - pos - 8 - hlen:
            return [
                f"impossible length: a message record at byte {base + pos:,} claims "
                f"{dlen:,} bytes of data, {len(data) - pos - 8 - hlen:,} remain in its chunk"
            ]
        pos += 8 + hlen + dlen
    return []


# -- salvage -----------------------------------------------------------------------------------


def salvage_work(src: Path, dst: Path, head: bytes) -> SalvageWork | None:
    """The copy of a ROS 1 bag's readable messages into a new format 2.0 .bag: a V1.2 bag
    converted, a 2.0 bag recovered up to its damage (None: not a ROS 1 bag)."""
    if head.startswith(V12_MAGIC):
        if dst.suffix != ".bag":
            raise RecordingError(f"{dst}: converting a ROS 1 bag writes a .bag file")
        return lambda tmp: convert_ros1_v12(src, tmp, dst)
    if head.startswith(MAGIC):
        if dst.suffix != ".bag":
            raise RecordingError(f"{dst}: salvage of a ROS 1 bag writes a .bag file")
        return lambda tmp: _salvage(src, tmp, dst)
    return None


def _fields(header: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(header):
        (n,) = struct.unpack_from("<I", header, pos)
        item = header[pos + 4 : pos + 4 + n]
        pos += 4 + n
        key, _, value = item.partition(b"=")
        out[key.decode("latin-1")] = value
    return out


def _records(buf: BinaryIO) -> Iterator[tuple[dict[str, bytes], bytes, bool]]:
    """(header fields, data, complete) of each record; a cut last record gives complete=False
    (with empty fields when even its header is cut). A clean end of the buffer just stops."""
    while True:
        raw = buf.read(4)
        if not raw:
            return
        if len(raw) < 4:
            yield {}, b"", False
            return
        (hlen,) = struct.unpack("<I", raw)
        header = buf.read(hlen)
        raw = buf.read(4)
        if len(header) < hlen or len(raw) < 4:
            yield {}, b"", False
            return
        (dlen,) = struct.unpack("<I", raw)
        data = buf.read(dlen)
        yield _fields(header), data, len(data) == dlen
        if len(data) < dlen:
            return


def _op(fields: dict[str, bytes]) -> int:
    return fields.get("op", b"\0")[0]


def _u32(b: bytes) -> int:
    return int(struct.unpack("<I", b[:4])[0])


def _time_ns(b: bytes) -> int:
    sec, nsec = struct.unpack("<II", b[:8])
    return int(sec) * 1_000_000_000 + int(nsec)


def _decompress_partial(kind: str, data: bytes) -> bytes:
    """Decompress as much of a (possibly cut) chunk as the codec can give."""
    if kind == "none":
        return data
    if kind == "bz2":
        d = bz2.BZ2Decompressor()
        try:
            return d.decompress(data)
        except (OSError, EOFError, ValueError):
            return b""
    if kind == "lz4":
        return lz4_partial(data)
    raise RecordingError(f"unknown chunk compression {kind!r}")


def _ros1_claimed(fh: BinaryIO, size: int) -> int | None:
    """Message count the bag's own index claims (chunk info records), None if it is unreadable."""
    fh.seek(len(MAGIC))
    try:
        fields, _, _ = next(_records(fh))
        index_pos = struct.unpack("<Q", fields["index_pos"][:8])[0]
    except (StopIteration, KeyError, struct.error):
        return None
    if not 0 < index_pos < size:
        return None
    fh.seek(index_pos)
    total, seen = 0, False
    for f, data, complete in _records(fh):
        if not complete:
            return None
        if _op(f) == OP_CHUNK_INFO:
            seen = True
            for i in range(0, len(data) - 7, 8):
                total += _u32(data[i + 4 : i + 8])
    return total if seen else None


def _complete_msgdef(msgtype: str, msgdef: str, md5sum: str) -> tuple[str, str]:
    """(definition, md5) with every type it uses written out, so the copy opens anywhere.

    Some recorders store a shallow `message_definition` (no `MSG:` sections); reading such a
    copy fails with "Type 'std_msgs/msg/Header' is unknown". The missing types come from the
    stock ROS 1 typestore; the original is kept when the result would not match its md5."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    try:
        ts = get_typestore(Stores.EMPTY)
        typs = get_types_from_msg(msgdef, msgtype) if msgdef.strip() else {}
        default = default_typestore(True)
        merged = dict(typs)
        todo = list(typs) or [msgtype]
        while todo:  # what the definitions reference but do not define
            name = todo.pop()
            fields = merged.get(name) or default.fielddefs.get(name)
            if fields is None:
                continue
            merged.setdefault(name, fields)
            for _f, (kind, sub) in fields[1]:
                todo += [r for r in referenced(kind, sub) if r not in merged]
        ts.register(merged)
        fill_missing(ts, default, [msgtype])
        full, md5 = ts.generate_msgdef(msgtype)
    except Exception:  # keep what the file had when it cannot be completed
        return msgdef, md5sum
    if md5sum and md5 != md5sum:
        return msgdef, md5sum
    return full, md5


def _ros1_connections(fh: BinaryIO) -> dict[int, dict[str, str]]:
    """Every connection record readable anywhere in the file: inside chunks and in the index
    section at the end (a first pass, so messages met before their record are kept)."""
    conns: dict[int, dict[str, str]] = {}

    def take(fields: dict[str, bytes], data: bytes) -> None:
        cid = _u32(fields["conn"])
        c = {k: v.decode("utf-8", "replace") for k, v in _fields(data).items()}
        c.setdefault("topic", fields.get("topic", b"").decode("utf-8", "replace"))
        conns.setdefault(cid, c)

    fh.seek(len(MAGIC))
    try:
        for fields, data, complete in _records(fh):
            op = _op(fields)
            if op == OP_CHUNK:
                inner = _decompress_partial(fields.get("compression", b"none").decode(), data)
                for f2, d2, ok2 in _records(io.BytesIO(inner)):
                    if not ok2 or not f2:
                        break
                    if _op(f2) == OP_CONNECTION:
                        take(f2, d2)
            elif op == OP_CONNECTION and complete:
                take(fields, data)
            elif not complete:
                break
    except (KeyError, struct.error, ValueError, UnicodeDecodeError, RecordingError):
        pass  # damaged past here: keep the records found so far
    fh.seek(len(MAGIC))
    return conns


@dataclass
class _Copy:
    """A ROS 1 copy being written: its writer, what it holds so far, and why it stopped."""

    writer: Any
    recovered: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    stopped: str = ""

    def count(self, topic: str) -> None:
        """One more message copied on `topic`."""
        self.recovered += 1
        self.per_topic[topic] = self.per_topic.get(topic, 0) + 1


@contextlib.contextmanager
def _copying(tmp: Path) -> Iterator[_Copy]:
    """A format 2.0 bag written at `tmp` while the caller walks the records: a damaged record
    ends the walk (noted in `stopped`) and the copy is closed; any other error aborts it."""
    from rosbags.rosbag1 import Writer

    writer = Writer(tmp)
    writer.open()
    copy = _Copy(writer)
    try:
        yield copy
    except (KeyError, struct.error, ValueError, UnicodeDecodeError) as err:
        copy.stopped = f"damaged record ({type(err).__name__}: {err})"
    except BaseException:
        with contextlib.suppress(Exception):
            writer.abort()
        raise
    writer.close()


def _salvage(src: Path, tmp: Path, dst: Path) -> SalvageResult:
    conns: dict[int, dict[str, str]] = {}
    out_conns: dict[int, Any] = {}
    lost_conn = 0
    size = src.stat().st_size
    with src.open("rb") as fh:
        claimed = _ros1_claimed(fh, size)
        conns.update(_ros1_connections(fh))
        with _copying(tmp) as w:
            writer = w.writer

            def handle(fields: dict[str, bytes], data: bytes) -> None:
                nonlocal lost_conn
                op = _op(fields)
                if op == OP_CONNECTION:
                    cid = _u32(fields["conn"])
                    c = {k: v.decode("utf-8", "replace") for k, v in _fields(data).items()}
                    c.setdefault("topic", fields.get("topic", b"").decode("utf-8", "replace"))
                    conns.setdefault(cid, c)
                elif op == OP_MSGDATA:
                    cid = _u32(fields["conn"])
                    if cid not in conns:
                        lost_conn += 1
                        return
                    if cid not in out_conns:
                        c = conns[cid]
                        latching = c.get("latching")
                        msgtype = normalize_msgtype(c["type"])
                        msgdef, md5 = _complete_msgdef(
                            msgtype, c.get("message_definition", ""), c.get("md5sum", "")
                        )
                        out_conns[cid] = writer.add_connection(
                            c["topic"],
                            msgtype,
                            msgdef=msgdef,
                            md5sum=md5,
                            callerid=c.get("callerid"),
                            latching=int(latching) if latching and latching.isdigit() else None,
                        )
                    writer.write(out_conns[cid], _time_ns(fields["time"]), data)
                    w.count(conns[cid]["topic"])

            for fields, data, complete in _records(fh):
                op = _op(fields)
                if op == OP_CHUNK:
                    kind = fields.get("compression", b"none").decode()
                    inner = _decompress_partial(kind, data)
                    for f2, d2, ok2 in _records(io.BytesIO(inner)):
                        if not ok2 or not f2:
                            w.stopped = f"a message cut off inside the chunk at byte {fh.tell()}"
                            break
                        handle(f2, d2)
                    if not complete:
                        w.stopped = w.stopped or f"the file ends inside a chunk (size {size} bytes)"
                        break
                elif op in (OP_CONNECTION, OP_MSGDATA) and complete:
                    handle(fields, data)
                elif op in (OP_BAGHEADER, OP_IDXDATA, OP_CHUNK_INFO):
                    continue
                elif not complete:
                    w.stopped = f"the file ends inside a record (size {size} bytes)"
                    break
                else:
                    w.stopped = f"unrecognised record (op {op}) at byte {fh.tell()}: damaged data"
                    break
    stopped = w.stopped
    if lost_conn:
        stopped += f"; {lost_conn} messages skipped (their connection record was lost)"
    return SalvageResult(
        src, dst, "ros1 bag", w.recovered, claimed, w.per_topic, stopped.lstrip("; ")
    )


def convert_ros1_v12(src: Path, tmp: Path, dst: Path | None = None) -> SalvageResult:
    """Rewrite a format 1.2 bag (`#ROSRECORD V1.2`, ROS before 2010) at `src` as format 2.0 at
    `tmp` (reported as `dst`); a cut or damaged tail stops the copy (`stopped` says where).

    The layout is the one ROS's own recorder wrote and `rosbag`'s `_BagReader102_*` read: after
    the version line, an optional file header record (op 0x03, `index_pos`, padded to 4096
    bytes; a bag without it is "unindexed"), then in arrival order a definition record (op 0x01:
    `topic`, `type`, `md5`, `def`, no data) before each topic's first message and the message
    records (op 0x02: `topic`, `type`, `md5`, `sec`, `nsec`, optional `latching`/`callerid`),
    and, when the recorder closed the file, one index record per topic at `index_pos` (op 0x04:
    `ver`=0, `topic`, `type`, `count`; data `count` x (sec, nsec, position)). A topic without
    its own definition record takes the definition of another topic with the same md5 or type
    (as `rosbag` does). The index only gives `claimed` (messages per topic it lists); the
    records themselves are copied, so an unindexed bag converts the same way."""
    dst = tmp if dst is None else dst
    seen = _V12Seen()
    size = src.stat().st_size
    with src.open("rb") as fh:
        fh.seek(len(V12_MAGIC))
        with _copying(tmp) as w:
            _copy_v12_records(fh, w, seen, size)
    return SalvageResult(
        src,
        dst,
        "ros1 bag format 1.2, converted to 2.0",
        w.recovered,
        sum(seen.claimed_topics.values()) if seen.indexed else None,
        w.per_topic,
        w.stopped,
        seen.claimed_topics if seen.indexed else None,
    )


# A V1.2 message definition: (type, md5, definition text).
_V12Def = tuple[str, str, str]


@dataclass
class _V12Seen:
    """What a V1.2 conversion has read so far; kept outside the record walk so that a damaged
    record, which ends the walk with an exception `_copying` turns into `stopped`, loses
    nothing already counted."""

    defs: dict[str, _V12Def] = field(default_factory=dict)  # by topic
    by_md5: dict[str, _V12Def] = field(default_factory=dict)
    by_type: dict[str, _V12Def] = field(default_factory=dict)
    out_conns: dict[str, Any] = field(default_factory=dict)  # topic -> the copy's connection
    claimed_topics: dict[str, int] = field(default_factory=dict)  # what the index lists
    indexed: bool = False


def _text(fields: dict[str, bytes], key: str) -> str:
    """A V1.2 header field as text (absent: empty; undecodable bytes replaced)."""
    return fields.get(key, b"").decode("utf-8", "replace")


def _copy_v12_records(fh: BinaryIO, w: _Copy, seen: _V12Seen, size: int) -> None:
    """Walk the records after the version line into the copy: definitions are remembered,
    messages written (their connection added at the first), index records counted; a cut
    record, a message with no definition or an unknown op sets `w.stopped` and ends the walk."""
    for fields, data, complete in _records(fh):
        if not complete:
            w.stopped = f"the file ends inside a record (size {size} bytes)"
            break
        op = _op(fields)
        topic = _text(fields, "topic")
        if op == OP_V12_MSGDEF:
            new = (_text(fields, "type"), _text(fields, "md5"), _text(fields, "def"))
            seen.defs.setdefault(topic, new)
            seen.by_md5.setdefault(new[1], new)
            seen.by_type.setdefault(new[0], new)
        elif op == OP_MSGDATA:
            if topic not in seen.out_conns:
                typ, md5 = _text(fields, "type"), _text(fields, "md5")
                entry = seen.defs.get(topic) or seen.by_md5.get(md5) or seen.by_type.get(typ)
                if entry is None:
                    w.stopped = (
                        f"a message on {topic} ({typ or 'no type'}) before any "
                        f"definition of its type, at byte {fh.tell()}"
                    )
                    break
                seen.out_conns[topic] = _v12_connection(w.writer, topic, entry, fields)
            sec, nsec = _u32(fields["sec"]), _u32(fields["nsec"])
            w.writer.write(seen.out_conns[topic], sec * 1_000_000_000 + nsec, data)
            w.count(topic)
        elif op == OP_BAGHEADER:
            continue  # the file header: only its padding follows
        elif op == OP_IDXDATA:
            seen.indexed = True
            seen.claimed_topics[topic] = seen.claimed_topics.get(topic, 0) + _u32(fields["count"])
        else:
            w.stopped = f"unrecognised record (op {op}) at byte {fh.tell()}: damaged data"
            break


def _v12_connection(writer: Any, topic: str, entry: _V12Def, fields: dict[str, bytes]) -> Any:
    """The copy's connection for `topic`, from the definition it takes (completed so the copy
    opens anywhere) and its first message's `callerid` and `latching`."""
    msgtype = normalize_msgtype(entry[0])
    msgdef, md5 = _complete_msgdef(msgtype, entry[2], entry[1])
    latching = fields.get("latching")
    return writer.add_connection(
        topic,
        msgtype,
        msgdef=msgdef,
        md5sum=md5,
        callerid=_text(fields, "callerid") or None,
        latching=1 if latching and latching != b"0" else None,
    )


# -- sources -----------------------------------------------------------------------------------


class Ros1Source(AnySource):
    """One or several format 2.0 bags read with rosbags' AnyReader."""

    walk = staticmethod(structure_problems)

    def recording_order(self, topics: list[str]) -> RecordingOrder | None:
        """Per topic and bag, the log times in the index's (chunk, offset) order."""
        out: RecordingOrder = {t: [] for t in topics}
        conns = [c for c in self.reader.connections if c.topic in out]
        owners: list[Any] = [getattr(c, "owner", None) for c in conns]
        if conns and all(hasattr(o, "indexes") for o in owners):
            for c, o in zip(conns, owners, strict=True):
                entries = sorted(o.indexes[c.id], key=lambda e: (e.chunk_pos, e.offset))
                name = Path(o.path).name if len(self.paths) > 1 else self.path.name
                out[c.topic].append((name, np.array([e.time for e in entries], dtype=np.int64)))
        return out


class Ros1V12Source(Ros1Source):
    """A ROS 1 format V1.2 bag (`#ROSRECORD V1.2`), read through a format 2.0 copy.

    rosbags reads format 2.0 only, so at open the records are rewritten (salvage's
    `convert_ros1_v12`, byte for byte per message) into a temporary 2.0 bag that AnyReader then
    reads; the copy is removed on close. Everything the user sees names the original file, and
    the recording id is the original's. A cut or damaged V1.2 file is refused with the salvage
    hint, like a cut 2.0 bag; an index that disagrees with the records is listed in `warnings`.
    """

    def __init__(self, path: Path) -> None:
        self._tmpdir: Path | None = Path(tempfile.mkdtemp(prefix="vilam-ros1-v12-"))
        try:
            copy = self._tmpdir / f"{path.stem}.v2.bag"
            try:
                result = convert_ros1_v12(path, copy, path)
            except LIBRARY_ERRORS as err:
                raise to_recording_error(path, err, "reading format V1.2:") from err
            if result.stopped:
                raise RecordingError(
                    f"{path}: truncated or damaged file (ROS 1 format V1.2: {result.stopped}; "
                    f"{result.recovered} messages before it); " + SALVAGE_HINT.format(path=path)
                )
            super().__init__([copy], path, "ros1 bag format V1.2 (read through a 2.0 copy)")
        except BaseException:
            self._remove_copy()
            raise
        self.paths = [path]
        kind = "indexed" if result.claimed_topics is not None else "unindexed"
        self.notes = [
            f"ROS 1 format V1.2 ({kind}): read through a format 2.0 copy made at open "
            f"({result.recovered} messages); `vilam-viz inspect {path} --salvage NEW.bag` "
            "keeps such a copy",
            *self.notes,
        ]
        for topic, n in sorted((result.claimed_topics or {}).items()):
            got = result.per_topic.get(topic, 0)
            if got != n:
                self.warnings = [
                    *self.warnings,
                    f"{topic}: the V1.2 index lists {n} messages, the file holds {got}",
                ]

    def _remove_copy(self) -> None:
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None

    def close(self) -> None:
        """Close the reader and remove the format 2.0 copy."""
        try:
            super().close()
        finally:
            self._remove_copy()


def check_magic(p: Path) -> bytes:
    """The magic of a ROS 1 bag this reader opens (format 2.0 or 1.2); else one clear error."""
    head = sniff(p)
    if head.startswith(MAGIC):
        return MAGIC
    if head.startswith(V12_MAGIC):
        return V12_MAGIC
    if head.startswith((b"#ROSBAG V", b"#ROSRECORD V")):
        line = head.split(b"\n", 1)[0].decode(errors="replace")
        raise RecordingError(
            f"{p}: ROS 1 bag version line {line!r} is not read (only '#ROSBAG V2.0' and "
            "'#ROSRECORD V1.2', as ROS wrote them); convert it to format V2.0 with ROS 1's tools"
        )
    raise RecordingError(
        f"{p}: not a ROS 1 bag (unrecognised content: garbage or another file type)"
    )


def claims(path: Path, head: bytes) -> bool:
    """A file named .bag or starting with a ROS 1 version line (an MCAP named .bag excepted)."""
    if path.is_dir() or head.startswith(MCAP_MAGIC):
        return False
    return path.suffix.lower() == ".bag" or head.startswith((b"#ROSBAG", b"#ROSRECORD"))


def open_bag(p: Path) -> Source:
    """A format 2.0 bag, or a V1.2 bag through a 2.0 copy; one clear error for anything else."""
    magic = check_magic(p)
    if p.suffix.lower() != ".bag":
        raise RecordingError(f"{p}: this is a ROS 1 bag; give it a .bag suffix to open it")
    if magic == V12_MAGIC:
        return Ros1V12Source(p)
    return Ros1Source([p], p, "ros1 bag")


def open_bags(paths: Sequence[Path]) -> Source:
    """Several format 2.0 bags (a split recording) read as one run, merged by time."""
    for p in paths:
        check_exists(p)
        if p.suffix != ".bag" or p.is_dir():
            raise RecordingError(f"{p}: only ROS 1 .bag files can be opened together as one run")
        if check_magic(p) != MAGIC:
            raise RecordingError(
                f"{p}: ROS 1 format V1.2 bags are opened one at a time; convert each with "
                f"`vilam-viz inspect {p} --salvage NEW.bag` to merge them"
            )
    return Ros1Source(paths, paths[0], f"ros1 bag ({len(paths)} files merged by time)")


FORMAT = RecordingFormat("ros1", claims, open_bag, structure_problems, salvage_work)


def _check_write_path(path: Path) -> None:
    if path.suffix.lower() != ".bag":
        raise RecordingError(f"{path}: a ros1 recording must be a .bag file")


def _open_writer(inner: Path, compression: str, chunk_bytes: int | None) -> Any:
    from rosbags.rosbag1 import Writer

    writer = Writer(inner)
    if compression != "none":
        writer.set_compression(Writer.CompressionFormat[compression.upper()])
    if chunk_bytes:
        writer.chunk_threshold = int(chunk_bytes)
    return writer


WRITE = WriteTarget("ros1", True, ("none", "lz4", "bz2"), _check_write_path, None, _open_writer)
