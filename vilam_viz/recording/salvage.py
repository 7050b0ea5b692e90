"""Recover the readable prefix of a truncated or unindexed ROS 1 bag or MCAP into a new file, and
read ROS 1 format V1.2 bags through a format 2.0 copy."""

# rosbags has no reindex (bags.md §4), so ROS 1 bags are scanned record by record here: chunks are
# decompressed (none/bz2/lz4, a cut last chunk incrementally) and every complete message is
# rewritten with rosbags' Writer. MCAP goes through mcap's NonSeekingReader, which yields messages
# up to the damage, into mcap's Writer. The original is only ever opened for reading; the output is
# written under a temporary name and renamed when complete.

from __future__ import annotations

import bz2
import contextlib
import io
import logging
import os
import shutil
import struct
import tempfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from vilam_viz.errors import RecordingError
from vilam_viz.recording.damage import LIBRARY_ERRORS, SALVAGE_HINT, to_recording_error
from vilam_viz.recording.sources import (
    MCAP_MAGIC,
    ROS1_MAGIC,
    ROS1_V12_MAGIC,
    AnySource,
    sniff,
)
from vilam_viz.recording.topics import normalize_msgtype

log = logging.getLogger(__name__)

OP_MSGDATA, OP_BAGHEADER, OP_IDXDATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
OP_V12_MSGDEF = 1  # format 1.2: the definition record before a topic's first message


@dataclass
class SalvageResult:
    """What was recovered: `claimed` is what the file's own index says (None when it is lost)."""

    source: Path
    output: Path
    format: str
    recovered: int
    claimed: int | None
    per_topic: dict[str, int] = field(default_factory=dict)
    stopped: str = ""  # why reading stopped before the end, if it did
    claimed_topics: dict[str, int] | None = None  # per topic, where the index says (format 1.2)

    def summary(self) -> str:
        """What was recovered, in one line."""
        claim = (
            "the file's index is lost, so it claims no count"
            if self.claimed is None
            else (f"the file claims {self.claimed}")
        )
        stop = f"; stopped at: {self.stopped}" if self.stopped else ""
        if self.format.startswith("ros1 bag format 1.2"):
            claim = "unindexed" if self.claimed is None else f"its index lists {self.claimed}"
            return (
                f"converted ROS 1 format V1.2 to 2.0: recovered {self.recovered} messages into "
                f"{self.output} ({claim}){stop}"
            )
        return f"recovered {self.recovered} messages into {self.output} ({claim}){stop}"


def salvage(path: Path | str, out: Path | str) -> SalvageResult:
    """Copy every readable message of a damaged ROS 1 bag or MCAP at `path` into `out`."""
    src, dst = Path(path), Path(out)
    if not src.is_file():
        raise RecordingError(f"{src}: salvage needs a .bag or .mcap file")
    if dst.exists():  # also refuses writing over the original
        raise RecordingError(f"{dst}: salvage output exists already; choose a new file name")
    head = sniff(src)
    if head.startswith(ROS1_V12_MAGIC):
        if dst.suffix != ".bag":
            raise RecordingError(f"{dst}: converting a ROS 1 bag writes a .bag file")
        return _atomic(dst, lambda tmp: convert_ros1_v12(src, tmp, dst))
    if head.startswith(ROS1_MAGIC):
        if dst.suffix != ".bag":
            raise RecordingError(f"{dst}: salvage of a ROS 1 bag writes a .bag file")
        return _atomic(dst, lambda tmp: _salvage_ros1(src, tmp, dst))
    if head.startswith(MCAP_MAGIC):
        if dst.suffix != ".mcap":
            raise RecordingError(f"{dst}: salvage of an MCAP writes a .mcap file")
        return _atomic(dst, lambda tmp: _salvage_mcap(src, tmp, dst))
    raise RecordingError(
        f"{src}: salvage works on ROS 1 bags and MCAP files only (unrecognised content)"
    )


def _atomic(dst: Path, work: Any) -> SalvageResult:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent))
    try:
        tmp = tmpdir / dst.name
        result: SalvageResult = work(tmp)
        os.replace(tmp, dst)
        return result
    finally:
        for p in tmpdir.iterdir():
            p.unlink()
        tmpdir.rmdir()


# -- ROS 1 -------------------------------------------------------------------------------------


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
        import lz4.frame

        lz = lz4.frame.LZ4FrameDecompressor()
        out = bytearray()
        step = 1 << 16
        try:
            for i in range(0, len(data), step):
                out += lz.decompress(data[i : i + step])
        except RuntimeError:
            pass  # a cut or damaged frame: keep what came out before it
        return bytes(out)
    raise RecordingError(f"unknown chunk compression {kind!r}")


def _ros1_claimed(fh: BinaryIO, size: int) -> int | None:
    """Message count the bag's own index claims (chunk info records), None if it is unreadable."""
    fh.seek(len(ROS1_MAGIC))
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

    from vilam_viz.recording.sources import default_typestore, fill_missing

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
                todo += [r for r in _refs(kind, sub) if r not in merged]
        ts.register(merged)
        fill_missing(ts, default, [msgtype])
        full, md5 = ts.generate_msgdef(msgtype)
    except Exception:  # keep what the file had when it cannot be completed
        return msgdef, md5sum
    if md5sum and md5 != md5sum:
        return msgdef, md5sum
    return full, md5


def _refs(kind: int, sub: Any) -> list[str]:
    if kind == 2:
        return [sub]
    if kind in (3, 4):
        (ekind, esub), _n = sub
        return _refs(ekind, esub)
    return []


def _ros1_connections(fh: BinaryIO) -> dict[int, dict[str, str]]:
    """Every connection record readable anywhere in the file: inside chunks and in the index
    section at the end (a first pass, so messages met before their record are kept)."""
    conns: dict[int, dict[str, str]] = {}

    def take(fields: dict[str, bytes], data: bytes) -> None:
        cid = _u32(fields["conn"])
        c = {k: v.decode("utf-8", "replace") for k, v in _fields(data).items()}
        c.setdefault("topic", fields.get("topic", b"").decode("utf-8", "replace"))
        conns.setdefault(cid, c)

    fh.seek(len(ROS1_MAGIC))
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
    fh.seek(len(ROS1_MAGIC))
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


def _salvage_ros1(src: Path, tmp: Path, dst: Path) -> SalvageResult:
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
    defs: dict[str, tuple[str, str, str]] = {}  # topic -> (type, md5, definition)
    by_md5: dict[str, tuple[str, str, str]] = {}
    by_type: dict[str, tuple[str, str, str]] = {}
    out_conns: dict[str, Any] = {}
    claimed_topics: dict[str, int] = {}
    indexed = False
    size = src.stat().st_size

    def text(fields: dict[str, bytes], key: str) -> str:
        return fields.get(key, b"").decode("utf-8", "replace")

    with src.open("rb") as fh:
        fh.seek(len(ROS1_V12_MAGIC))
        with _copying(tmp) as w:
            writer = w.writer
            for fields, data, complete in _records(fh):
                if not complete:
                    w.stopped = f"the file ends inside a record (size {size} bytes)"
                    break
                op = _op(fields)
                topic = text(fields, "topic")
                if op == OP_V12_MSGDEF:
                    new = (text(fields, "type"), text(fields, "md5"), text(fields, "def"))
                    defs.setdefault(topic, new)
                    by_md5.setdefault(new[1], new)
                    by_type.setdefault(new[0], new)
                elif op == OP_MSGDATA:
                    if topic not in out_conns:
                        typ, md5 = text(fields, "type"), text(fields, "md5")
                        entry = defs.get(topic) or by_md5.get(md5) or by_type.get(typ)
                        if entry is None:
                            w.stopped = (
                                f"a message on {topic} ({typ or 'no type'}) before any "
                                f"definition of its type, at byte {fh.tell()}"
                            )
                            break
                        msgtype = normalize_msgtype(entry[0])
                        msgdef, md5 = _complete_msgdef(msgtype, entry[2], entry[1])
                        latching = fields.get("latching")
                        out_conns[topic] = writer.add_connection(
                            topic,
                            msgtype,
                            msgdef=msgdef,
                            md5sum=md5,
                            callerid=text(fields, "callerid") or None,
                            latching=1 if latching and latching != b"0" else None,
                        )
                    sec, nsec = _u32(fields["sec"]), _u32(fields["nsec"])
                    writer.write(out_conns[topic], sec * 1_000_000_000 + nsec, data)
                    w.count(topic)
                elif op == OP_BAGHEADER:
                    continue  # the file header: only its padding follows
                elif op == OP_IDXDATA:
                    indexed = True
                    claimed_topics[topic] = claimed_topics.get(topic, 0) + _u32(fields["count"])
                else:
                    w.stopped = f"unrecognised record (op {op}) at byte {fh.tell()}: damaged data"
                    break
    return SalvageResult(
        src,
        dst,
        "ros1 bag format 1.2, converted to 2.0",
        w.recovered,
        sum(claimed_topics.values()) if indexed else None,
        w.per_topic,
        w.stopped,
        claimed_topics if indexed else None,
    )


class Ros1V12Source(AnySource):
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


# -- MCAP --------------------------------------------------------------------------------------


def _mcap_claimed(src: Path) -> int | None:
    from mcap.reader import make_reader

    try:
        with src.open("rb") as fh:
            summary = make_reader(fh).get_summary()
    except LIBRARY_ERRORS:
        return None
    if summary is None or summary.statistics is None:
        return None
    return int(summary.statistics.message_count)


def _mcap_records(fh: BinaryIO, size: int) -> Iterator[Any]:
    """Schema, Channel and Message records in file order, including those of a cut last chunk.

    mcap's own readers need each chunk whole, so a file cut inside a (often single, large)
    chunk would give nothing; here the chunk's records are decompressed as far as they go and
    parsed with mcap's StreamReader. Returns at the end of the data section; raises _Stop where
    the file is cut or damaged.
    """
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    fh.seek(len(MCAP_MAGIC))
    while True:
        pos = fh.tell()
        head = fh.read(9)
        if not head:
            raise _Stop("the file ends without a footer")
        if len(head) < 9:
            raise _Stop(f"the file ends inside a record at byte {pos}")
        op, length = head[0], struct.unpack("<Q", head[1:])[0]
        if op == 0 or op > 0x0F:
            raise _Stop(f"damaged data at byte {pos} (opcode {op:#x})")
        body = fh.read(length)
        cut = len(body) < length
        if op == 0x0F or op == 0x02:  # DataEnd / Footer: the data section is over
            return
        if op == 0x06:
            # start u64, end u64, uncompressed size u64, crc u32, compression (u32 + str), records (u64 + bytes)
            if len(body) < 32:
                raise _Stop(f"the file ends inside a chunk header at byte {pos}")
            usize, crc, clen = struct.unpack_from("<QII", body, 16)
            comp = body[32 : 32 + clen].decode("utf-8", "replace")
            data = body[32 + clen + 8 :]
            inner = _decompress_mcap(comp, data, usize)
            if not cut and crc and len(inner) == usize and zlib.crc32(inner) != crc:
                raise _Stop(f"chunk at byte {pos} fails its CRC (damaged data)")
            bio = io.BytesIO(inner)
            try:
                for rec in StreamReader(bio, skip_magic=True).records:
                    if isinstance(rec, Schema | Channel | Message):
                        yield rec
            except EndOfFile:
                pass  # StreamReader's way of saying the chunk's records are done (or cut)
            except LIBRARY_ERRORS:
                raise _Stop(f"the chunk at byte {pos} is damaged") from None
            if cut:
                raise _Stop(f"the file ends inside the chunk at byte {pos}")
            continue
        if cut:
            raise _Stop(f"the file ends inside a record at byte {pos}")
        if op in (0x03, 0x04, 0x05):
            try:
                for rec in StreamReader(io.BytesIO(head + body), skip_magic=True).records:
                    yield rec
            except LIBRARY_ERRORS:
                raise _Stop(f"damaged record at byte {pos}") from None


class _Stop(Exception):
    """Reading a damaged file stopped here (the message says why)."""


def _decompress_mcap(kind: str, data: bytes, usize: int) -> bytes:
    if kind == "":
        return data
    if kind == "zstd":
        import zstandard

        d = zstandard.ZstdDecompressor().decompressobj()
        try:
            return d.decompress(data)
        except zstandard.ZstdError:
            return b""
    if kind == "lz4":
        return _decompress_partial("lz4", data)
    raise _Stop(f"unknown chunk compression {kind!r}")


def _salvage_mcap(src: Path, tmp: Path, dst: Path) -> SalvageResult:
    from mcap.records import Channel, Schema
    from mcap.writer import Writer

    from vilam_viz.recording.sources import mcap_profile

    claimed = _mcap_claimed(src)
    profile = mcap_profile(src)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    topics: dict[int, str] = {}
    pending_channels: dict[int, Any] = {}
    per_topic: dict[str, int] = {}
    recovered = 0
    stopped = ""
    with src.open("rb") as fh, tmp.open("wb") as out:
        w = Writer(out)
        w.start(profile=profile, library="vilam-viz salvage")
        try:
            for rec in _mcap_records(fh, src.stat().st_size):
                if isinstance(rec, Schema):
                    if rec.id not in schemas:
                        schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    pending_channels.setdefault(rec.id, rec)
                else:
                    cid = rec.channel_id
                    if cid not in channels:
                        ch = pending_channels.get(cid)
                        if ch is None:
                            continue  # its channel record was lost
                        channels[cid] = w.register_channel(
                            ch.topic,
                            ch.message_encoding,
                            schemas.get(ch.schema_id, 0),
                            dict(ch.metadata),
                        )
                        topics[cid] = ch.topic
                    w.add_message(
                        channels[cid], rec.log_time, rec.data, rec.publish_time, rec.sequence
                    )
                    recovered += 1
                    per_topic[topics[cid]] = per_topic.get(topics[cid], 0) + 1
        except _Stop as why:
            stopped = str(why)
        w.finish()
    return SalvageResult(
        src, dst, f"mcap (profile {profile!r})", recovered, claimed, per_topic, stopped
    )
