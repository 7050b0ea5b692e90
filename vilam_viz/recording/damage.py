"""Turn the many exceptions rosbags, mcap and sqlite raise on bad files into one-line
RecordingErrors."""

# The libraries leak unwrapped KeyError, UnicodeDecodeError, OverflowError, struct.error and sqlite
# errors on damaged input (see the verified notes, bags.md §3), so the reader catches this tuple at
# every boundary and classifies the message into what a user can act on.

from __future__ import annotations

import re
import sqlite3
import struct
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import McapError
from rosbags.highlevel import AnyReaderError
from rosbags.rosbag1 import ReaderError as Rosbag1Error
from rosbags.rosbag2 import ReaderError as Rosbag2Error
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from vilam_viz.errors import RecordingError

try:  # optional codecs that rosbags and mcap use for compressed chunks
    from zstandard import ZstdError
except ImportError:  # pragma: no cover
    ZstdError = McapError  # type: ignore[misc,assignment]

LIBRARY_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Rosbag1Error,
    Rosbag2Error,
    SerdeError,
    TypesysError,
    McapError,
    ZstdError,
    sqlite3.Error,
    struct.error,
    KeyError,
    IndexError,
    ValueError,  # includes UnicodeDecodeError and mcap's CRCValidationError
    OverflowError,
    EOFError,
    OSError,
    NameError,  # mcap_ros2 on ROS 1 field names
    RuntimeError,
    AssertionError,  # rosbags asserts on inconsistent records
)

SALVAGE_HINT = "recover the readable part with `vilam-viz inspect {path} --salvage OUT`"


def classify(err: BaseException) -> str:
    """A short, actionable description of what is wrong with the file."""
    text = str(err.args[0]) if err.args else str(err)
    text = re.sub(r"\('(.*)',\)", r"\1", text)  # rosbags re-wraps args: "x: ('inner',)"
    low = text.lower()
    name = type(err).__name__
    if "seems to be empty" in low or (name == "EndOfFile" and "empty" in low):
        return "empty file"
    if "not indexed" in low:
        return "bag is not indexed (the recorder probably crashed)"
    if (
        "index looks damaged" in low
        or "end magic is invalid" in low
        or name in {"RecordLengthLimitExceeded", "EndOfFile"}
        or "malformed" in low
        or "header could not be read" in low
        or "could not read" in low
        or "field size is too large" in low
    ):
        return f"truncated or damaged file ({text})"
    if isinstance(err, AssertionError):  # rosbags asserts on records that contradict each other
        return "truncated or damaged file (records that contradict each other)"
    if (
        isinstance(err, UnicodeDecodeError)
        or "file magic is invalid" in low
        or name == "InvalidMagic"
        or "not a database" in low
        or "unrecognized storage format" in low
    ):
        return "not a recording: unrecognised content (garbage or another file type)"
    if "no type definitions" in low:
        return "no message definitions in the file and none known for its types"
    if "serialization format" in low:
        return f"unsupported serialization format ({text})"
    if "database files are missing" in low:
        return f"metadata.yaml lists storage files that do not exist ({text})"
    if isinstance(err, OSError):
        return f"cannot read file ({err.strerror or text})"
    return f"{name}: {text}" if text else name


def to_recording_error(path: Path | str, err: BaseException, when: str = "") -> RecordingError:
    """RecordingError naming the file, what went wrong and, for damaged files, how to salvage."""
    what = classify(err)
    p = Path(path)
    if p.suffix in (".bag", ".mcap") and p.is_file():  # say where the file is broken, if known
        found = [
            x
            for x in structure_problems(p)
            if x.startswith(("impossible length", "the record at byte"))
        ]
        if found:
            what += f" ({found[0]})"
    hint = ""
    if what.startswith(("truncated", "bag is not indexed")):
        hint = "; " + SALVAGE_HINT.format(path=path)
    where = f" {when}" if when else ""
    return RecordingError(f"{path}:{where} {what}{hint}")


# -- structure checks for `inspect`: what the index-driven readers never look at ----------------

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
_ROS1_CHUNK, _ROS1_CHUNK_INFO, _ROS1_BAG_HEADER, _ROS1_CONNECTION = 0x05, 0x06, 0x03, 0x07
_MCAP_FOOTER, _MCAP_CHUNK, _MCAP_CHUNK_INDEX = 0x02, 0x06, 0x08
_MAX_LISTED = 3  # problems of one kind listed one by one; the rest are counted


def structure_problems(path: Path, deep: bool = False) -> list[str]:
    """Impossible record lengths, chunks the index does not list (data appended after the
    index), chunks whose uncompressed-size field is wrong, and trailing bytes, from a walk over
    every top-level record of a .bag or .mcap.

    An uncompressed ROS 1 chunk's size field must equal its data length (checked always); a
    compressed chunk's is checked by decompressing it, only when `deep` (`inspect --verify`,
    which reads every message anyway)."""
    try:
        with path.open("rb") as f:
            head = f.read(len(ROS1_MAGIC))
            if head == ROS1_MAGIC:
                return _ros1_structure(path, f, deep)
            if head[: len(MCAP_MAGIC)] == MCAP_MAGIC:
                return _mcap_structure(path, f)
    except OSError as err:
        return [f"cannot read the file's structure ({err.strerror or err})"]
    except (struct.error, ValueError) as err:  # a walk bug must not hide the real problem
        return [f"cannot walk the file's records ({err})"]
    return []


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


def _ros1_structure(path: Path, f: BinaryIO, deep: bool = False) -> list[str]:
    size = path.stat().st_size
    problems: list[str] = []
    chunks: list[tuple[int, int]] = []  # (position, data length)
    listed: set[int] = set()
    sizes: list[tuple[int, str, int, int]] = []  # wrong size fields: (pos, codec, claimed, real)
    infos: dict[int, tuple[int, int, list[int]]] = {}  # chunk pos -> (start, end, connections)
    topics: dict[int, str] = {}
    index_pos = 0
    pos = len(ROS1_MAGIC)
    while pos < size:
        f.seek(pos)
        raw = f.read(4)
        if len(raw) < 4:
            problems.append(f"{size - pos} stray bytes at the end of the file (byte {pos})")
            break
        (hlen,) = struct.unpack("<I", raw)
        if hlen > size - pos - 8:
            problems.append(
                f"impossible length: the record at byte {pos} claims a {hlen:,}-byte header, "
                f"{size - pos - 4:,} bytes remain (the file is damaged from there)"
            )
            break
        fields = _ros1_fields(f.read(hlen))
        (dlen,) = struct.unpack("<I", f.read(4))
        if fields is None or "op" not in fields:
            problems.append(f"the record at byte {pos} has a damaged header")
            break
        if dlen > size - pos - 8 - hlen:
            problems.append(
                f"impossible length: the record at byte {pos} claims {dlen:,} bytes of data, "
                f"{size - pos - 8 - hlen:,} bytes remain (the file is damaged from there)"
            )
            break
        op = fields["op"][:1]
        if op == bytes([_ROS1_BAG_HEADER]) and len(fields.get("index_pos", b"")) == 8:
            (index_pos,) = struct.unpack("<Q", fields["index_pos"])
        elif op == bytes([_ROS1_CHUNK]):
            chunks.append((pos, dlen))
            codec = fields.get("compression", b"none").decode("latin-1")
            claimed = fields.get("size", b"")
            claimed_n = struct.unpack("<I", claimed)[0] if len(claimed) == 4 else None
            if codec == "none" and claimed_n is not None and claimed_n != dlen:
                sizes.append((pos, codec, claimed_n, dlen))
            elif deep and claimed_n is not None and codec in ("bz2", "lz4"):
                real = _decompressed_size(codec, f.read(dlen))
                if real is not None and real != claimed_n:
                    sizes.append((pos, codec, claimed_n, real))
                f.seek(pos + 8 + hlen)
            if codec == "none" and len(problems) < 2 * _MAX_LISTED:
                problems += _ros1_chunk_records(f.read(dlen), pos + 8 + hlen)
        elif op == bytes([_ROS1_CHUNK_INFO]) and len(fields.get("chunk_pos", b"")) == 8:
            (cpos,) = struct.unpack("<Q", fields["chunk_pos"])
            listed.add(cpos)
            span = [_ros1_time(fields.get(k, b"")) for k in ("start_time", "end_time")]
            data = f.read(dlen)
            conns = [struct.unpack_from("<I", data, i)[0] for i in range(0, len(data) - 7, 8)]
            infos[cpos] = (span[0], span[1], conns)
        elif op == bytes([_ROS1_CONNECTION]) and len(fields.get("conn", b"")) == 4:
            topics[struct.unpack("<I", fields["conn"])[0]] = fields.get("topic", b"?").decode(
                "utf-8", "replace"
            )
        pos += 8 + hlen + dlen
    problems += _size_problems(path, sizes, infos, topics)
    if index_pos == 0:  # unindexed: the reader says so and salvage recovers it
        return problems
    if index_pos > size:
        problems.append(f"the bag header puts the index at byte {index_pos:,}, past the end")
    unlisted = [(p, n) for p, n in chunks if p not in listed]
    for p, n in unlisted[:_MAX_LISTED]:
        where = "after the index" if p > index_pos else "not in the index"
        problems.append(
            f"data past the index: a chunk at byte {p:,} ({n:,} bytes) is {where}; "
            "readers skip its messages"
        )
    if len(unlisted) > _MAX_LISTED:
        problems.append(f"{len(unlisted) - _MAX_LISTED} more chunks are not in the index")
    missing = sorted(listed - {p for p, _ in chunks})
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
    for pos, codec, claimed, real in sizes[:_MAX_LISTED]:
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
    if len(sizes) > _MAX_LISTED:
        out.append(f"{len(sizes) - _MAX_LISTED} more chunks have a wrong uncompressed size")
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


def _mcap_structure(path: Path, f: BinaryIO) -> list[str]:
    size = path.stat().st_size
    problems: list[str] = []
    chunks: list[tuple[int, int]] = []
    listed: set[int] = set()
    footer = False
    pos = len(MCAP_MAGIC)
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
        if op == _MCAP_CHUNK:
            chunks.append((pos, length))
        elif op == _MCAP_CHUNK_INDEX and length >= 24:
            listed.add(struct.unpack("<Q", f.read(24)[16:24])[0])
        pos += 9 + length
        if op == _MCAP_FOOTER:
            footer = True
            f.seek(pos)
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                problems.append(f"no end magic after the footer (byte {pos:,})")
            elif size > pos + len(MCAP_MAGIC):
                problems.append(
                    f"data past the end: {size - pos - len(MCAP_MAGIC):,} bytes after the "
                    "closing magic; readers skip them"
                )
            break
    if not footer:
        return problems  # a truncated MCAP: the reader reports it, salvage recovers it
    if listed:
        unlisted = [(p, n) for p, n in chunks if p not in listed]
        for p, n in unlisted[:_MAX_LISTED]:
            problems.append(
                f"data past the index: a chunk at byte {p:,} ({n:,} bytes) is not in the "
                "summary's chunk index; indexed readers skip its messages"
            )
        if len(unlisted) > _MAX_LISTED:
            problems.append(f"{len(unlisted) - _MAX_LISTED} more chunks are not in the index")
    return problems
