"""What every recording format shares: the Source interface, the format descriptor the registry
holds, the salvage result, and turning library exceptions into one-line RecordingErrors."""

# The libraries leak unwrapped KeyError, UnicodeDecodeError, OverflowError, struct.error and sqlite
# errors on damaged input (see the verified notes, bags.md §3), so the reader catches this tuple at
# every boundary and classifies the message into what a user can act on.

from __future__ import annotations

import re
import sqlite3
import struct
from collections.abc import Callable, Collection, Generator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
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


Walk = Callable[[Path, bool], list[str]]  # a format's structure walk: (file, deep) -> problems
MAX_LISTED = 3  # problems of one kind listed one by one; the rest are counted


def to_recording_error(
    path: Path | str, err: BaseException, when: str = "", walk: Walk | None = None
) -> RecordingError:
    """RecordingError naming the file, what went wrong and, for damaged files, how to salvage;
    `walk` (the format's structure walk) says where a .bag or .mcap is broken, if it can."""
    what = classify(err)
    p = Path(path)
    if walk is not None and p.suffix in (".bag", ".mcap") and p.is_file():
        found = [
            x for x in walk(p, False) if x.startswith(("impossible length", "the record at byte"))
        ]
        if found:
            what += f" ({found[0]})"
    hint = ""
    if what.startswith(("truncated", "bag is not indexed")):
        hint = "; " + SALVAGE_HINT.format(path=path)
    where = f" {when}" if when else ""
    return RecordingError(f"{path}:{where} {what}{hint}")


def walk_file(
    path: Path, magic: bytes, walk: Callable[[Path, BinaryIO, bool], list[str]], deep: bool
) -> list[str]:
    """`walk` over a file that starts with `magic` (the file positioned after it); [] for any
    other file, and one line for a file that cannot be read or walked."""
    try:
        with path.open("rb") as f:
            if f.read(len(magic)) == magic:
                return walk(path, f, deep)
    except OSError as err:
        return [f"cannot read the file's structure ({err.strerror or err})"]
    except (struct.error, ValueError) as err:  # a walk bug must not hide the real problem
        return [f"cannot walk the file's records ({err})"]
    return []


def lz4_partial(data: bytes) -> bytes:
    """Decompress as much of a (possibly cut) lz4 frame as it gives (ROS 1 and MCAP chunks)."""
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


def check_exists(p: Path) -> None:
    """One clear error for a path that is missing or an empty file."""
    if not p.exists():
        raise RecordingError(f"{p}: no such file or folder")
    if p.is_file() and p.stat().st_size == 0:
        raise RecordingError(f"{p}: empty file")


def sniff(path: Path) -> bytes:
    """The first bytes of a file (its magic number)."""
    with path.open("rb") as fh:
        return fh.read(16)


Decoder = Callable[[bytes | memoryview], Any]
RawMessage = tuple[str, int, bytes | memoryview]  # topic, log time ns, serialized bytes
RecordingOrder = dict[str, list[tuple[str, np.ndarray]]]  # topic -> (file name, log times)


@dataclass(frozen=True)
class TopicMeta:
    """One topic as the file's index or metadata describes it."""

    name: str
    msgtype: str  # ROS 2 style name (`sensor_msgs/msg/Image`); schema name for non-ROS encodings
    count: int | None  # message count the index/metadata claims (None: no index)
    encoding: str  # "ros1", "cdr", or the file's own encoding name
    decodable: bool  # a definition for msgtype is known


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

    # -- what `inspect` asks of a format (defaults: nothing more to say) --------------------

    walk: Walk | None = None  # the format's structure walk over one storage file

    def structure_problems(self, deep: bool = False) -> list[str]:
        """Problems a walk over the storage files' records finds (see `damage`)."""
        if self.walk is None:
            return []
        return [p for path in self.paths for p in self.walk(path, deep)]

    def recording_order(self, topics: list[str]) -> RecordingOrder | None:
        """Per topic and storage file, the log times in the order they were recorded (file
        order); None where the format cannot give that order."""
        return None

    def storage_counts(self) -> dict[str, tuple[int, str]] | None:
        """Per-topic (count, type) read straight from the storage files, where they can
        disagree with the metadata (rosbag2 folders); None elsewhere."""
        return None

    def report_notes(self) -> list[str]:
        """Notes `inspect` adds about how this source got its counts."""
        return []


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


SalvageWork = Callable[[Path], SalvageResult]  # writes the copy at a temporary path


@dataclass(frozen=True)
class RecordingFormat:
    """One recording format as the registry (`formats/__init__.py`) holds it.

    `claims(path, head)` says whether a file (or folder; `head` is b"" then) is this format's,
    `open` opens it, `structure_problems(path, deep)` walks one storage file's records (None: no
    walk of its own), and `salvage(src, dst, head)` gives the work that copies the readable part
    of `src` (None: not this format's file; None as a whole: no salvage)."""

    name: str
    claims: Callable[[Path, bytes], bool]
    open: Callable[[Path], Source]
    structure_problems: Walk | None = None
    salvage: Callable[[Path, Path, bytes], SalvageWork | None] | None = None


@dataclass(frozen=True)
class WriteTarget:
    """One format `RecordingWriter` writes (`formats/__init__.py`'s WRITE_TARGETS holds them).

    `ros1`: ROS 1 serialization and the Noetic typestore (else CDR and Humble); `check_path`
    refuses, in one line, a path this format cannot be written to; `bare_suffix`: the suffix of a
    bare storage file (rosbags writes a folder around it, which is unwrapped on close; None:
    the output is the path itself); `open(inner, compression, chunk_bytes)` gives the rosbags
    writer (not yet opened)."""

    name: str
    ros1: bool
    compressions: tuple[str, ...]
    check_path: Callable[[Path], None]
    bare_suffix: str | None
    open: Callable[[Path, str, int | None], Any]
