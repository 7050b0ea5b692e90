"""Raw message sources behind one small interface: rosbags AnyReader, and an mcap-library adapter."""

# AnyReader covers ROS 1 bags (one or several), rosbag2 folders (sqlite3 and mcap) and bare
# .db3/.mcap files with the ROS 2 profile. It cannot read ROS 1 messages inside MCAP (profile
# 'ros1') or profile-'' files, so those go through `mcap.reader` for the raw bytes and a rosbags
# typestore built from the file's schemas to deserialize (bags.md §2 and §7). Definitions missing
# from a file are filled from the matching stock typestore (ROS 1 Noetic or ROS 2 Humble).

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Collection, Generator, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Channel, Schema
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from vilam_viz.errors import RecordingError
from vilam_viz.recording.damage import LIBRARY_ERRORS, to_recording_error
from vilam_viz.recording.topics import normalize_msgtype

log = logging.getLogger(__name__)

ROS1_MAGIC = b"#ROSBAG V2.0\n"
ROS1_V12_MAGIC = b"#ROSRECORD V1.2\n"  # what ROS's recorder wrote before format 2.0 (2010)
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
STORAGE_SUFFIXES = {".bag", ".mcap", ".db3"}

Decoder = Callable[[bytes | memoryview], Any]
RawMessage = tuple[str, int, bytes | memoryview]  # topic, log time ns, serialized bytes


@dataclass(frozen=True)
class TopicMeta:
    """One topic as the file's index or metadata describes it."""

    name: str
    msgtype: str  # ROS 2 style name (`sensor_msgs/msg/Image`); schema name for non-ROS encodings
    count: int | None  # message count the index/metadata claims (None: no index)
    encoding: str  # "ros1", "cdr", or the file's own encoding name
    decodable: bool  # a definition for msgtype is known


def default_typestore(ros1: bool) -> Typestore:
    """Stock types for filling definitions a file lacks; Noetic has no tf2_msgs, so add TFMessage."""
    if not ros1:
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(
        get_types_from_msg(
            "geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"
        )
    )
    return ts


def fill_missing(ts: Typestore, default: Typestore, msgtypes: Collection[str]) -> None:
    """Register, from `default`, the types in `msgtypes` (and what they use) that `ts` lacks.

    File definitions win; only what is needed is registered (registering a whole store costs
    about 0.2 s of class generation)."""
    missing: dict[str, Any] = {}
    todo = [normalize_msgtype(t) for t in msgtypes]
    while todo:
        name = todo.pop()
        if name in missing or name in ts.fielddefs or name not in default.fielddefs:
            continue
        missing[name] = default.fielddefs[name]
        for _field, (kind, sub) in missing[name][1]:
            todo += _referenced(kind, sub)
    if missing:
        ts.register(missing)


def _referenced(kind: int, sub: Any) -> list[str]:
    """Type names a field refers to (NAME, or ARRAY/SEQUENCE of NAME)."""
    if kind == 2:  # Nodetype.NAME
        return [sub]
    if kind in (3, 4):  # ARRAY, SEQUENCE: ((kind, sub), length)
        (ekind, esub), _n = sub
        return _referenced(ekind, esub)
    return []


def _layout(ts: Typestore, name: str, seen: frozenset[str] = frozenset()) -> Any:
    """A type's wire layout, with type names left out: field names and kinds, nested types
    expanded (what decides how its bytes deserialize)."""
    if name in seen or name not in ts.fielddefs:
        return ("?", name)

    def field(kind: int, sub: Any) -> Any:
        if kind == 2:  # NAME
            return _layout(ts, sub, seen | {name})
        if kind in (3, 4):  # ARRAY, SEQUENCE: ((kind, sub), length)
            (ekind, esub), n = sub
            return (kind, field(ekind, esub), n)
        return (kind, sub)

    return tuple((fname, field(kind, sub)) for fname, (kind, sub) in ts.fielddefs[name][1])


def common_msgtype(ts: Typestore, types: Collection[str], counts: dict[str, int]) -> str | None:
    """For a topic whose connections carry several types: the one to decode them all with when
    every type has the same wire layout (ROS 1 bags from before tf2 mix `tf/tfMessage` and
    `tf2_msgs/TFMessage` on /tf, both `geometry_msgs/TransformStamped[] transforms`); the type
    with the most messages, a tie going to the name that sorts last (`tf2_msgs/…` over `tf/…`).
    None when the layouts differ or a type is unknown."""
    names = sorted(types)
    if any(t not in ts.fielddefs for t in names):
        return None
    first = _layout(ts, names[0])
    if any(_layout(ts, t) != first for t in names[1:]):
        return None
    return max(names, key=lambda t: (counts.get(t, 0), t))


def _decompress_if_zstd(raw: bytes | memoryview) -> bytes | memoryview:
    # rosbag2 per-message compression without metadata.yaml: CDR starts 00 01/00 00, never zstd's magic
    if bytes(raw[:4]) == ZSTD_MAGIC:
        import zstandard

        return zstandard.ZstdDecompressor().decompress(bytes(raw))
    return raw


class Source:
    """Interface of a raw message source. `messages` yields in (approximately) log-time order."""

    path: Path  # what the user opened (file or folder; the first file of a list)
    paths: list[Path]  # storage files, for the recording id
    format: str
    topics: dict[str, TopicMeta]
    start_ns: int
    end_ns: int  # last log time (inclusive)
    skipped: dict[str, str] = {}  # noqa: RUF012 - topics left undecodable on purpose, and why
    warnings: list[str] = []  # noqa: RUF012 - definition problems that do not stop reading
    notes: list[str] = []  # noqa: RUF012 - how the file was read, when that is worth saying

    def messages(self, topics: Collection[str]) -> Generator[RawMessage, None, None]:
        """The raw messages of `topics`, in log-time order."""
        raise NotImplementedError

    def decoder(self, topic: str) -> Decoder:
        """The function that deserializes `topic`'s raw messages."""
        raise NotImplementedError

    def close(self) -> None:
        """Close the file(s)."""
        raise NotImplementedError

    def last(self, topic: str) -> RawMessage | None:
        """The last message of `topic` in log time (a full pass over that topic here)."""
        out = None
        for m in self.messages([topic]):
            if out is None or m[1] >= out[1]:
                out = m
        return out

    @property
    def message_count(self) -> int | None:
        """The messages the index or metadata claims, over all topics (None: unknown)."""
        counts = [t.count for t in self.topics.values()]
        return None if any(c is None for c in counts) else sum(c or 0 for c in counts)


SERVICE_EVENT = re.compile(r"^[^/]+/srv/[^/]+_Event$")


class TolerantAnyReader(AnyReader):
    """AnyReader whose type registration survives real bags' definitions: a connection whose
    definition does not parse (rosbag2 service events, `…/srv/X_Event`) or names types it does
    not define (a shallow ROS 1 `message_definition` without its `MSG:` sections) no longer
    refuses the whole bag. Missing types come from the stock typestore; what still cannot be
    decoded is listed in `skipped` (topic -> reason) and left undecodable; a digest mismatch is
    kept as a note in `mismatched` rather than an error."""

    skipped: dict[str, str]
    mismatched: list[str]

    def _open(self) -> None:
        from rosbags.interfaces import MessageDefinitionFormat

        for reader in self.readers:
            assert self.stack is not None
            self.stack.enter_context(reader)
        self.skipped, self.mismatched = {}, []
        connections = [c for r in self.readers for c in r.connections]
        default = self.default_typestore
        defined = [c for c in connections if c.msgdef.format != MessageDefinitionFormat.NONE]
        typs: dict[str, Any] = {}
        digests: dict[str, str] = {}
        if not defined and default is not None:
            typs.update(default.fielddefs)
        for c in defined:
            if SERVICE_EVENT.match(c.msgtype):
                self.skipped[c.topic] = f"service-event topic ({c.msgtype}); skipped"
                continue
            try:
                if c.msgdef.format == MessageDefinitionFormat.MSG:
                    found = get_types_from_msg(c.msgdef.data, c.msgtype)
                else:
                    sep = "=" * 80 + "\n"
                    found = {}
                    data = c.msgdef.data
                    parts = data.split(sep)[1:] if data.startswith(f"{sep}IDL: ") else [data]
                    for part in parts:
                        found.update(
                            get_types_from_idl(
                                part.split("\n", 1)[1] if part.startswith("IDL: ") else part
                            )
                        )
            except Exception as err:  # rosbags raises several kinds on definitions it cannot parse
                self.skipped[c.topic] = (
                    f"definition of {c.msgtype} does not parse ({type(err).__name__})"
                )
                continue
            typs.update({k: v for k, v in found.items() if k not in typs})
            if c.digest:
                digests[c.msgtype] = c.digest
        if (
            default is not None
        ):  # types the definitions use but do not define (shallow ROS 1 msgdefs)
            todo = [
                r for v in typs.values() for _f, (kind, sub) in v[1] for r in _referenced(kind, sub)
            ]
            while todo:
                name = todo.pop()
                if name in typs or name not in default.fielddefs:
                    continue
                typs[name] = default.fielddefs[name]
                todo += [r for _f, (kind, sub) in typs[name][1] for r in _referenced(kind, sub)]
        unknown = _unresolved(typs)
        for c in defined:
            if c.topic not in self.skipped and c.msgtype in unknown:
                self.skipped[c.topic] = (
                    f"{c.msgtype} uses types the bag does not define: {unknown[c.msgtype]}"
                )
        typestore = get_typestore(Stores.EMPTY)
        typestore.register({k: v for k, v in typs.items() if k not in unknown})
        gen = typestore.hash_rihs01 if self.is2 else (lambda x: typestore.generate_msgdef(x)[1])
        for msgtype, digest in digests.items():
            if msgtype in unknown or msgtype not in typestore.fielddefs:
                continue
            try:
                have = gen(msgtype)
            except Exception:  # a hash rosbags cannot compute is not fatal
                continue
            if have != digest:
                self.mismatched.append(f"{msgtype}: definition hash {digest} != {have}")
        self.connections = connections
        self.typestore = typestore


def _unresolved(typs: dict[str, Any]) -> dict[str, str]:
    """msgtype -> the first referenced type that is defined nowhere (transitively)."""
    out: dict[str, str] = {}
    changed = True
    while changed:
        changed = False
        for name, (_consts, fields) in typs.items():
            if name in out:
                continue
            for _f, (kind, sub) in fields:
                for ref in _referenced(kind, sub):
                    if ref not in typs or ref in out:
                        out[name] = ref if ref not in typs else out[ref]
                        changed = True
                        break
                if name in out:
                    break
    return out


class AnySource(Source):
    """rosbags AnyReader over ROS 1 bags, rosbag2 folders and bare ROS 2 .mcap/.db3 files."""

    def __init__(self, paths: Sequence[Path], display: Path, fmt: str) -> None:
        self.path = display
        self.format = fmt
        self._ros1 = all(p.suffix == ".bag" for p in paths)
        default = default_typestore(self._ros1)
        try:
            self.reader = TolerantAnyReader(list(paths), default_typestore=default)
            self.reader.open()
        except LIBRARY_ERRORS as err:
            raise to_recording_error(display, err) from err
        try:
            ts = self.reader.typestore
            fill_missing(ts, default, [c.msgtype for c in self.reader.connections])
            self.paths = self._storage_files(paths)
            self._conns: dict[str, list[Any]] = {}
            for c in self.reader.connections:
                self._conns.setdefault(c.topic, []).append(c)
            self.topics = {}
            notes: list[str] = []
            for name, info in self.reader.topics.items():
                counts: dict[str, int] = {}
                for c in info.connections:
                    t = normalize_msgtype(c.msgtype)
                    counts[t] = counts.get(t, 0) + int(c.msgcount)
                msgtype = (
                    next(iter(counts)) if len(counts) == 1 else "mixed:" + ",".join(sorted(counts))
                )
                if len(counts) > 1:
                    common = common_msgtype(ts, counts, counts)
                    if common is not None:
                        mix = " and ".join(f"{t} ({n})" for t, n in sorted(counts.items()))
                        notes.append(
                            f"{name}: connections of {mix}, one wire layout: all read as {common}"
                        )
                        msgtype = common
                self.topics[name] = TopicMeta(
                    name,
                    msgtype,
                    int(info.msgcount),
                    "ros1" if self._ros1 else "cdr",
                    msgtype in ts.fielddefs and name not in self.reader.skipped,
                )
            self.notes = notes
            self.skipped = dict(self.reader.skipped)
            self.warnings = list(self.reader.mismatched)
            count = self.reader.message_count
            self.start_ns = int(self.reader.start_time) if count else 0
            self.end_ns = max(int(self.reader.end_time) - 1, self.start_ns) if count else 0
        except LIBRARY_ERRORS as err:
            self.close()
            raise to_recording_error(display, err) from err

    @staticmethod
    def _storage_files(paths: Sequence[Path]) -> list[Path]:
        out: list[Path] = []
        for p in paths:
            if p.is_dir():
                out += sorted(x for x in p.iterdir() if x.suffix in STORAGE_SUFFIXES)
            else:
                out.append(p)
        return out

    def messages(self, topics: Collection[str]) -> Generator[RawMessage, None, None]:
        """The raw messages of `topics`, in log-time order."""
        conns = [c for t in topics for c in self._conns.get(t, [])]
        if not conns:  # AnyReader yields EVERYTHING for an empty connection list
            return
        try:
            for conn, t, raw in self.reader.messages(connections=conns):
                yield conn.topic, t, raw
        except LIBRARY_ERRORS as err:
            raise to_recording_error(self.path, err, "while reading messages:") from err

    def last(self, topic: str) -> RawMessage | None:
        """The last message of `topic`, reading only the recording's final seconds when it can."""
        conns = self._conns.get(topic, [])
        if not conns:
            return None
        for window in (5 * 10**9, None):  # the tail first, then everything
            start = None if window is None else max(self.end_ns - window, self.start_ns)
            out = None
            try:
                for conn, t, raw in self.reader.messages(connections=conns, start=start):
                    if out is None or t >= out[1]:
                        out = (conn.topic, t, raw)
            except LIBRARY_ERRORS as err:
                raise to_recording_error(self.path, err, "while reading messages:") from err
            if out is not None:
                return out
        return None

    def decoder(self, topic: str) -> Decoder:
        """The function that deserializes `topic`'s raw messages."""
        meta = self.topics[topic]
        ts = self.reader.typestore
        typ = meta.msgtype
        if typ not in ts.fielddefs:
            raise RecordingError(f"{self.path}: no message definition for {typ} on {topic}")
        if self._ros1:
            ros1 = ts.deserialize_ros1
            return lambda raw: ros1(raw, typ)
        cdr = ts.deserialize_cdr
        return lambda raw: cdr(_decompress_if_zstd(raw), typ)

    def close(self) -> None:
        """Close the rosbags reader."""
        reader = getattr(self, "reader", None)
        if reader is not None and reader.stack is not None:
            reader.close()


class McapSource(Source):
    """MCAP read with the mcap library (ROS 1 profile, profile '', odd layouts rosbags rejects).

    The seeking reader is used when the file's summary allows it; mcap 1.6 fails on some valid
    layouts (a chunk index without channels in the summary), so it falls back to a full
    non-seeking read, in file order, for those.
    """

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
            raise to_recording_error(path, err) from err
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
            raise to_recording_error(self.path, err, "while reading messages:") from err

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


def sniff(path: Path) -> bytes:
    """The first bytes of a file (its magic number)."""
    with path.open("rb") as fh:
        return fh.read(16)


def mcap_profile(path: Path) -> str:
    """The profile string from an MCAP Header record (right after the magic)."""
    with path.open("rb") as fh:
        head = fh.read(8 + 1 + 8 + 4 + 256)
    if len(head) < 21 or head[8] != 0x01:
        return ""
    n = int.from_bytes(head[17:21], "little")
    return head[21 : 21 + n].decode("utf-8", errors="replace")


def open_source(
    path: Path | str | Sequence[Path | str], ros1_v12: Callable[[Path], Source] | None = None
) -> Source:
    """Open whatever the user pointed at; a RecordingError names the file and the problem.

    `ros1_v12` opens a ROS 1 format V1.2 bag (the reader passes salvage's `Ros1V12Source`,
    which converts it; salvage builds on this module, hence the argument); without it such a
    bag is refused with the way to convert it."""
    if isinstance(path, str | Path):
        return _open_one(Path(path), ros1_v12)
    paths = [Path(p) for p in path]
    if not paths:
        raise RecordingError("no recording given (empty list of paths)")
    if len(paths) == 1:
        return _open_one(paths[0], ros1_v12)
    for p in paths:
        _check_exists(p)
        if p.suffix != ".bag" or p.is_dir():
            raise RecordingError(f"{p}: only ROS 1 .bag files can be opened together as one run")
        if _check_ros1(p) != ROS1_MAGIC:
            raise RecordingError(
                f"{p}: ROS 1 format V1.2 bags are opened one at a time; convert each with "
                f"`vilam-viz inspect {p} --salvage NEW.bag` to merge them"
            )
    return AnySource(paths, paths[0], f"ros1 bag ({len(paths)} files merged by time)")


def _check_exists(p: Path) -> None:
    if not p.exists():
        raise RecordingError(f"{p}: no such file or folder")
    if p.is_file() and p.stat().st_size == 0:
        raise RecordingError(f"{p}: empty file")


def _check_ros1(p: Path) -> bytes:
    """The magic of a ROS 1 bag this reader opens (format 2.0 or 1.2); else one clear error."""
    head = sniff(p)
    if head.startswith(ROS1_MAGIC):
        return ROS1_MAGIC
    if head.startswith(ROS1_V12_MAGIC):
        return ROS1_V12_MAGIC
    if head.startswith((b"#ROSBAG V", b"#ROSRECORD V")):
        line = head.split(b"\n", 1)[0].decode(errors="replace")
        raise RecordingError(
            f"{p}: ROS 1 bag version line {line!r} is not read (only '#ROSBAG V2.0' and "
            "'#ROSRECORD V1.2', as ROS wrote them); convert it to format V2.0 with ROS 1's tools"
        )
    raise RecordingError(
        f"{p}: not a ROS 1 bag (unrecognised content: garbage or another file type)"
    )


def _open_one(p: Path, ros1_v12: Callable[[Path], Source] | None = None) -> Source:
    _check_exists(p)
    if p.is_dir():
        meta = p / "metadata.yaml"
        if not meta.exists():
            inside = sorted(x.name for x in p.iterdir() if x.suffix in STORAGE_SUFFIXES)[:5]
            packed = sorted(x.name for x in p.iterdir() if x.suffix == ".zstd")[:3]
            extra = f"; open one of its files directly: {', '.join(inside)}" if inside else ""
            if packed and not inside:
                extra = (
                    f"; its files are zstd-compressed ({', '.join(packed)}): decompress them first"
                )
            raise RecordingError(
                f"{p}: folder has no metadata.yaml, so it is not a rosbag2 recording{extra}"
            )
        storage, files = _rosbag2_metadata(meta)
        missing = [f for f in files if not (p / f).exists()]
        if missing:
            raise RecordingError(
                f"{p}: metadata.yaml lists {len(missing)} of {len(files)} storage files that do not "
                f"exist (first: {missing[0]})"
            )
        return AnySource([p], p, f"rosbag2 folder ({storage})")
    head = sniff(p)
    suffix = p.suffix.lower()
    if head.startswith(MCAP_MAGIC):
        profile = mcap_profile(p)
        if profile == "ros2" and suffix == ".mcap":
            return AnySource([p], p, "mcap (ros2 profile)")
        return McapSource(p, profile)
    if suffix == ".bag" or head.startswith((b"#ROSBAG", b"#ROSRECORD")):
        magic = _check_ros1(p)
        if suffix != ".bag":
            raise RecordingError(f"{p}: this is a ROS 1 bag; give it a .bag suffix to open it")
        if magic == ROS1_V12_MAGIC:
            if ros1_v12 is None:
                raise RecordingError(
                    f"{p}: ROS 1 format V1.2; convert it with "
                    f"`vilam-viz inspect {p} --salvage NEW.bag` (rewrites it as format 2.0)"
                )
            return ros1_v12(p)
        return AnySource([p], p, "ros1 bag")
    if head.startswith(SQLITE_MAGIC):
        if suffix != ".db3":
            raise RecordingError(
                f"{p}: this is a sqlite3 rosbag2 file; give it a .db3 suffix to open it"
            )
        return AnySource([p], p, "sqlite3 (.db3 without metadata.yaml)")
    if head.startswith(ZSTD_MAGIC):
        raise RecordingError(
            f"{p}: zstd-compressed storage file; decompress it first (zstd -d {p.name})"
        )
    if suffix in {".mcap", ".db3"}:
        raise RecordingError(
            f"{p}: not a {suffix[1:]} file (unrecognised content: garbage or another file type)"
        )
    raise RecordingError(
        f"{p}: unrecognised recording format (expected .bag, .mcap, .db3 or a rosbag2 folder)"
    )


def _rosbag2_metadata(meta: Path) -> tuple[str, list[str]]:
    """(storage identifier, relative file paths) from a rosbag2 metadata.yaml."""
    import yaml

    try:
        info = (yaml.safe_load(meta.read_text(encoding="utf-8")) or {})[
            "rosbag2_bagfile_information"
        ]
        return str(info["storage_identifier"]), [
            str(f) for f in info.get("relative_file_paths") or []
        ]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        raise RecordingError(
            f"{meta}: unreadable rosbag2 metadata ({type(err).__name__}: {err})"
        ) from err
