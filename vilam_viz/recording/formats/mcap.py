"""MCAP files read with the mcap library (ROS 1 profile, profile '', layouts rosbags rejects): the
source, the walk over the file's records, and salvage of a cut or damaged file."""

# rosbags' AnyReader cannot read ROS 1 messages inside MCAP (profile 'ros1') or profile-'' files,
# so those go through `mcap.reader` for the raw bytes and a rosbags typestore built from the
# file's schemas to deserialize (bags.md §2 and §7). A ROS 2 profile .mcap is the rosbag2
# format's (rosbags reads it). Salvage goes through a record walk of its own that also parses a
# cut last chunk, into mcap's Writer.

from __future__ import annotations

import io
import logging
import struct
import zlib
from collections.abc import Collection, Generator, Iterator
from pathlib import Path
from typing import IO, Any, BinaryIO

import numpy as np
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Channel, Schema
from rosbags.typesys import get_types_from_idl, get_types_from_msg

from vilam_viz.errors import RecordingError
from vilam_viz.recording.formats.base import (
    LIBRARY_ERRORS,
    MAX_LISTED,
    Decoder,
    RawMessage,
    RecordingFormat,
    RecordingOrder,
    SalvageResult,
    SalvageWork,
    Source,
    TopicMeta,
    lz4_partial,
    to_recording_error,
    walk_file,
)
from vilam_viz.recording.formats.typestores import SERVICE_EVENT, common_msgtype, default_typestore
from vilam_viz.recording.topics import normalize_msgtype

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
_FOOTER, _CHUNK, _CHUNK_INDEX = 0x02, 0x06, 0x08


def mcap_profile(path: Path) -> str:
    """The profile string from an MCAP Header record (right after the magic)."""
    with path.open("rb") as fh:
        head = fh.read(8 + 1 + 8 + 4 + 256)
    if len(head) < 21 or head[8] != 0x01:
        return ""
    n = int.from_bytes(head[17:21], "little")
    return head[21 : 21 + n].decode("utf-8", errors="replace")


def is_ros2_mcap(path: Path, head: bytes) -> bool:
    """A ROS 2 profile .mcap: rosbags reads it, so it is the rosbag2 format's."""
    return (
        head.startswith(MAGIC) and path.suffix.lower() == ".mcap" and mcap_profile(path) == "ros2"
    )


def claims(path: Path, head: bytes) -> bool:
    """Any other MCAP file (ROS 1 profile, profile '', or a ROS 2 one not named .mcap)."""
    return head.startswith(MAGIC) and not is_ros2_mcap(path, head)


def log_times(path: Path, topics: list[str]) -> dict[str, np.ndarray]:
    """Per topic, the log times in file order (one non-seeking read)."""
    got: dict[str, list[int]] = {t: [] for t in topics}
    with path.open("rb") as fh:
        for _s, channel, m in NonSeekingReader(fh).iter_messages(
            topics=topics, log_time_order=False
        ):
            got[channel.topic].append(m.log_time)
    return {t: np.array(ts, dtype=np.int64) for t, ts in got.items()}


def count_records(path: Path, counts: dict[str, tuple[int, str]]) -> None:
    """Add to `counts` (topic -> (count, type)) the Message records of one file."""
    with path.open("rb") as fh:
        for schema, channel, _msg in NonSeekingReader(fh).iter_messages(log_time_order=False):
            prev = counts.get(channel.topic, (0, ""))
            typ = normalize_msgtype(schema.name) if schema is not None else ""
            counts[channel.topic] = (prev[0] + 1, typ)


# -- structure walk for `inspect`: what the index-driven readers never look at ----------------


def structure_problems(path: Path, deep: bool = False) -> list[str]:
    """Impossible record lengths, chunks the summary's index does not list and bytes past the
    closing magic, from a walk over every top-level record ([] for a file that is no MCAP)."""
    return walk_file(path, MAGIC, _walk, deep)


def _walk(path: Path, f: BinaryIO, deep: bool = False) -> list[str]:
    size = path.stat().st_size
    problems: list[str] = []
    chunks: list[tuple[int, int]] = []
    listed: set[int] = set()
    footer = False
    pos = len(MAGIC)
    while pos < size:
        f.seek(pos)
        raw = f.read(9)
        if len(raw) < 9:
            problems.append(f"{size - pos} stray bytes at the end of the file (byte {pos})")
            break
        op, length = raw[0], struct.unpack_from("<Q", raw, 1)[0]
        if length > size - pos - 9:
            problems.append(
                f"impossible length: the record at byte {pos} (opcode 0x{op:02x}) claims "
                f"{length:,} bytes, {size - pos - 9:,} remain (the file is damaged from there)"
            )
            break
        if op == _CHUNK:
            chunks.append((pos, length))
        elif op == _CHUNK_INDEX and length >= 24:
            listed.add(struct.unpack("<Q", f.read(24)[16:24])[0])
        pos += 9 + length
        if op == _FOOTER:
            footer = True
            f.seek(pos)
            if f.read(len(MAGIC)) != MAGIC:
                problems.append(f"no end magic after the footer (byte {pos:,})")
            elif size > pos + len(MAGIC):
                problems.append(
                    f"data past the end: {size - pos - len(MAGIC):,} bytes after the "
                    "closing magic; readers skip them"
                )
            break
    if not footer:
        return problems  # a truncated MCAP: the reader reports it, salvage recovers it
    if listed:
        unlisted = [(p, n) for p, n in chunks if p not in listed]
        for p, n in unlisted[:MAX_LISTED]:
            problems.append(
                f"data past the index: a chunk at byte {p:,} ({n:,} bytes) is not in the "
                "summary's chunk index; indexed readers skip its messages"
            )
        if len(unlisted) > MAX_LISTED:
            problems.append(f"{len(unlisted) - MAX_LISTED} more chunks are not in the index")
    return problems


# -- the source --------------------------------------------------------------------------------


class McapSource(Source):
    """MCAP read with the mcap library (ROS 1 profile, profile '', odd layouts rosbags rejects).

    The seeking reader is used when the file's summary allows it; mcap 1.6 fails on some valid
    layouts (a chunk index without channels in the summary), so it falls back to a full
    non-seeking read, in file order, for those.
    """

    walk = staticmethod(structure_problems)

    def __init__(self, path: Path, profile: str) -> None:
        self.path = path
        self.paths = [path]
        self.profile = profile
        self.format = f"mcap (profile {profile!r}, read with the mcap library)"
        self._fh: IO[bytes] = path.open("rb")
        self._seekable = True
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        counts: dict[int, int] | None = None
        start = end = 0
        try:
            try:
                summary = make_reader(self._fh).get_summary()
            except LIBRARY_ERRORS as err:
                log.debug("%s: no usable summary (%s); scanning the file", path, err)
                summary = None
            if summary is not None and summary.channels:
                self._schemas = dict(summary.schemas)
                self._channels = dict(summary.channels)
                if summary.statistics is not None:
                    counts = dict(summary.statistics.channel_message_counts)
                    start = summary.statistics.message_start_time
                    end = summary.statistics.message_end_time
                self._check_seekable_iteration()
            else:
                self._seekable = summary is not None and not summary.chunk_indexes
                if summary is not None:
                    self._schemas = dict(summary.schemas)
            if counts is None:
                counts, start, end = self._scan()
                self._claimed = False
            else:
                self._claimed = True
        except LIBRARY_ERRORS as err:
            self._fh.close()
            raise to_recording_error(path, err, walk=structure_problems) from err
        self.start_ns, self.end_ns = int(start), int(end)
        self._typestores = {True: default_typestore(True), False: default_typestore(False)}
        self._msgtypes: dict[int, tuple[str, str, bool]] = {}
        for cid, ch in self._channels.items():
            self._msgtypes[cid] = self._register(ch)
        self.topics = {}
        mixed: dict[str, dict[tuple[str, str], int]] = {}  # topic -> (type, encoding) -> count
        for cid, ch in sorted(self._channels.items()):
            msgtype, enc, ok = self._msgtypes[cid]
            prev = self.topics.get(ch.topic)
            n = counts.get(cid, 0)
            kinds = mixed.setdefault(ch.topic, {})
            kinds[(msgtype, enc)] = kinds.get((msgtype, enc), 0) + n
            if prev is not None:
                n += prev.count or 0
                ok = ok and prev.decodable
            self.topics[ch.topic] = TopicMeta(ch.topic, msgtype, n, enc, ok)
        notes = []
        for topic, kinds in mixed.items():
            if len(kinds) < 2:
                continue
            meta = self.topics[topic]
            encs = {e for _t, e in kinds}
            by_type = {t: n for (t, _e), n in kinds.items()}
            common = (
                common_msgtype(self._typestores[meta.encoding == "ros1"], by_type, by_type)
                if len(encs) == 1 and meta.decodable
                else None
            )
            if common is None:  # different layouts: no one type decodes them all
                name = "mixed:" + ",".join(sorted(by_type))
                self.topics[topic] = TopicMeta(topic, name, meta.count, meta.encoding, False)
            else:
                mix = " and ".join(f"{t} ({n})" for t, n in sorted(by_type.items()))
                notes.append(f"{topic}: channels of {mix}, one wire layout: all read as {common}")
                self.topics[topic] = TopicMeta(topic, common, meta.count, meta.encoding, True)
        self.notes = notes

    def _check_seekable_iteration(self) -> None:
        """Try the seeking reader on one message; fall back to non-seeking if it trips."""
        self._fh.seek(0)
        try:
            for _ in make_reader(self._fh).iter_messages(log_time_order=True):
                break
        except LIBRARY_ERRORS as err:
            log.debug("%s: seeking read failed (%s); using a non-seeking read", self.path, err)
            self._seekable = False

    def _scan(self) -> tuple[dict[int, int], int, int]:
        """One non-seeking pass: channels, schemas and counts of a file without a usable summary."""
        self._fh.seek(0)
        counts: dict[int, int] = {}
        start, end = 2**63 - 1, 0
        rd = NonSeekingReader(self._fh)
        for schema, channel, message in rd.iter_messages(log_time_order=False):
            self._channels.setdefault(channel.id, channel)
            if schema is not None:
                self._schemas.setdefault(schema.id, schema)
            counts[channel.id] = counts.get(channel.id, 0) + 1
            start, end = min(start, message.log_time), max(end, message.log_time)
        self._seekable = False
        return counts, (start if counts else 0), end

    def _register(self, ch: Channel) -> tuple[str, str, bool]:
        """(msgtype, encoding, decodable) for a channel; registers its schema in a typestore."""
        schema = self._schemas.get(ch.schema_id)
        enc = ch.message_encoding
        if schema is None:
            return f"(schemaless, {enc})", enc, False
        msgtype = normalize_msgtype(schema.name)
        if SERVICE_EVENT.match(msgtype):
            self.skipped = {**self.skipped, ch.topic: f"service-event topic ({msgtype}); skipped"}
            return msgtype, enc, False
        ros1 = enc == "ros1"
        if enc not in {"ros1", "cdr"}:
            return f"{schema.name} ({schema.encoding}/{enc})", enc, False
        ts = self._typestores[ros1]
        text = schema.data.decode("utf-8", errors="replace")
        try:
            if schema.encoding in {"ros1msg", "ros2msg"}:
                types = get_types_from_msg(text, msgtype)
            elif schema.encoding == "ros2idl":
                types = get_types_from_idl(text)
            else:
                types = {}
            new = {k: v for k, v in types.items() if k not in ts.fielddefs}
            if new:
                ts.register(new)
        except LIBRARY_ERRORS as err:
            log.warning("%s: cannot parse the schema of %s (%s)", self.path, ch.topic, err)
        return msgtype, enc, msgtype in ts.fielddefs

    def _iter(self, topics: Collection[str]) -> Iterator[tuple[Any, Any, Any]]:
        self._fh.seek(0)
        if self._seekable:
            yield from make_reader(self._fh).iter_messages(topics=list(topics), log_time_order=True)
        else:
            yield from NonSeekingReader(self._fh).iter_messages(
                topics=list(topics), log_time_order=False
            )

    def messages(self, topics: Collection[str]) -> Generator[RawMessage, None, None]:
        """The raw messages of `topics`, in log-time order."""
        if not topics:
            return
        try:
            for _schema, channel, message in self._iter(topics):
                yield channel.topic, message.log_time, message.data
        except LIBRARY_ERRORS as err:
            raise to_recording_error(
                self.path, err, "while reading messages:", walk=structure_problems
            ) from err

    def decoder(self, topic: str) -> Decoder:
        """The function that deserializes `topic`'s raw messages."""
        meta = self.topics[topic]
        if not meta.decodable:
            raise RecordingError(
                f"{self.path}: cannot decode {topic} ({meta.msgtype}, encoding {meta.encoding!r})"
            )
        ts = self._typestores[meta.encoding == "ros1"]
        typ = meta.msgtype
        if meta.encoding == "ros1":
            ros1 = ts.deserialize_ros1
            return lambda raw: ros1(raw, typ)
        cdr = ts.deserialize_cdr
        return lambda raw: cdr(raw, typ)

    @property
    def claimed(self) -> bool:
        """True when counts come from the file's statistics, False when counted by a scan."""
        return self._claimed

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

    def recording_order(self, topics: list[str]) -> RecordingOrder | None:
        """Per topic, the log times in file order (one non-seeking read)."""
        times = log_times(self.path, topics)
        return {t: [(self.path.name, times[t])] for t in topics}

    def report_notes(self) -> list[str]:
        """Say so when the counts come from a scan rather than the file's statistics."""
        if self.claimed:
            return []
        return ["the MCAP has no usable statistics; counts were taken by scanning it"]


# -- salvage -----------------------------------------------------------------------------------


def salvage_work(src: Path, dst: Path, head: bytes) -> SalvageWork | None:
    """The copy of an MCAP's readable messages into a new .mcap (None: not an MCAP)."""
    if not head.startswith(MAGIC):
        return None
    if dst.suffix != ".mcap":
        raise RecordingError(f"{dst}: salvage of an MCAP writes a .mcap file")
    return lambda tmp: _salvage(src, tmp, dst)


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

    fh.seek(len(MAGIC))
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
        return lz4_partial(data)
    raise _Stop(f"unknown chunk compression {kind!r}")


def _salvage(src: Path, tmp: Path, dst: Path) -> SalvageResult:
    from mcap.records import Channel, Schema
    from mcap.writer import Writer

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


def _open(path: Path) -> Source:
    return McapSource(path, mcap_profile(path))


FORMAT = RecordingFormat("mcap", claims, _open, structure_problems, salvage_work)
