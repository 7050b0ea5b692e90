"""The rosbags AnyReader source that the ROS 1 and rosbag2 formats share, with a type registration
that survives real bags' definitions."""

# AnyReader covers ROS 1 bags (one or several), rosbag2 folders (sqlite3 and mcap) and bare
# .db3/.mcap files with the ROS 2 profile. Definitions missing from a file are filled from the
# matching stock typestore (ROS 1 Noetic or ROS 2 Humble).

from __future__ import annotations

from collections.abc import Collection, Generator, Sequence
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader

from vilam_viz.errors import RecordingError
from vilam_viz.recording.formats.base import (
    LIBRARY_ERRORS,
    Decoder,
    RawMessage,
    Source,
    TopicMeta,
    to_recording_error,
)
from vilam_viz.recording.formats.typestores import (
    SERVICE_EVENT,
    StockTypes,
    common_msgtype,
    fill_missing,
    parsed_idl,
    parsed_msg,
    referenced,
    typestore_of,
)
from vilam_viz.recording.topics import normalize_msgtype

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
STORAGE_SUFFIXES = {".bag", ".mcap", ".db3"}


def _decompress_if_zstd(raw: bytes | memoryview) -> bytes | memoryview:
    # rosbag2 per-message compression without metadata.yaml: CDR starts 00 01/00 00, never zstd's magic
    if bytes(raw[:4]) == ZSTD_MAGIC:
        import zstandard

        return zstandard.ZstdDecompressor().decompress(bytes(raw))
    return raw


class TolerantAnyReader(AnyReader):
    """AnyReader whose type registration survives real bags' definitions: a connection whose
    definition does not parse (rosbag2 service events, `…/srv/X_Event`) or names types it does
    not define (a shallow ROS 1 `message_definition` without its `MSG:` sections) no longer
    refuses the whole bag. Missing types come from the stock typestore; what still cannot be
    decoded is listed in `skipped` (topic -> reason) and left undecodable; a digest mismatch is
    kept as a note in `mismatched` rather than an error."""

    skipped: dict[str, str]
    mismatched: list[str]
    stock: StockTypes | None = None  # set before `open`: made into a store only if a file needs it

    def _open(self) -> None:
        from rosbags.interfaces import MessageDefinitionFormat

        for reader in self.readers:
            assert self.stack is not None
            self.stack.enter_context(reader)
        self.skipped, self.mismatched = {}, []
        connections = [c for r in self.readers for c in r.connections]
        default = self.stock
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
                    found = parsed_msg(c.msgdef.data, c.msgtype)
                else:
                    sep = "=" * 80 + "\n"
                    found = {}  # a new dict: the parsed ones are shared
                    data = c.msgdef.data
                    parts = data.split(sep)[1:] if data.startswith(f"{sep}IDL: ") else [data]
                    for part in parts:
                        found.update(
                            parsed_idl(part.split("\n", 1)[1] if part.startswith("IDL: ") else part)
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
                r for v in typs.values() for _f, (kind, sub) in v[1] for r in referenced(kind, sub)
            ]
            while todo:
                name = todo.pop()
                if name in typs or name not in default.fielddefs:
                    continue
                typs[name] = default.fielddefs[name]
                todo += [r for _f, (kind, sub) in typs[name][1] for r in referenced(kind, sub)]
        unknown = _unresolved(typs)
        for c in defined:
            if c.topic not in self.skipped and c.msgtype in unknown:
                self.skipped[c.topic] = (
                    f"{c.msgtype} uses types the bag does not define: {unknown[c.msgtype]}"
                )
        typestore = typestore_of(
            {k: v for k, v in typs.items() if k not in unknown},
            [c.msgtype for c in connections],
            default,
        )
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
                for ref in referenced(kind, sub):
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
        default = StockTypes(self._ros1)
        try:
            self.reader = TolerantAnyReader(list(paths))
            self.reader.stock = default
            self.reader.open()
        except LIBRARY_ERRORS as err:
            raise to_recording_error(display, err, walk=self.walk) from err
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
            raise to_recording_error(display, err, walk=self.walk) from err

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
            raise to_recording_error(
                self.path, err, "while reading messages:", walk=self.walk
            ) from err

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
                raise to_recording_error(
                    self.path, err, "while reading messages:", walk=self.walk
                ) from err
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
