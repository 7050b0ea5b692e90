"""Turn the many exceptions rosbags, mcap and sqlite raise on bad files into one-line RecordingErrors.

The libraries leak unwrapped KeyError, UnicodeDecodeError, OverflowError, struct.error and sqlite
errors on damaged input (see the verified notes, bags.md §3), so the reader catches this tuple at
every boundary and classifies the message into what a user can act on.
"""

from __future__ import annotations

import re
import sqlite3
import struct
from pathlib import Path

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
    ):
        return f"truncated or damaged file ({text})"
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
    hint = ""
    if what.startswith(("truncated", "bag is not indexed")):
        hint = "; " + SALVAGE_HINT.format(path=path)
    where = f" {when}" if when else ""
    return RecordingError(f"{path}:{where} {what}{hint}")
