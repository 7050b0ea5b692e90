"""Open whatever the user pointed at as a raw message source, through the format registry
(`formats/`: one module per recording format)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import vilam_viz.recording.formats as formats
from vilam_viz.errors import RecordingError
from vilam_viz.recording.formats import ros1
from vilam_viz.recording.formats.anyreader import ZSTD_MAGIC, AnySource
from vilam_viz.recording.formats.base import (
    Decoder,
    RawMessage,
    Source,
    TopicMeta,
    check_exists,
    sniff,
)
from vilam_viz.recording.formats.mcap import McapSource, mcap_profile
from vilam_viz.recording.formats.typestores import common_msgtype, default_typestore, fill_missing


def open_source(path: Path | str | Sequence[Path | str]) -> Source:
    """Open whatever the user pointed at; a RecordingError names the file and the problem.

    One path goes to the first registered format that claims it; a list of paths is a split
    ROS 1 recording, read as one run merged by time."""
    if isinstance(path, str | Path):
        return _open_one(Path(path))
    paths = [Path(p) for p in path]
    if not paths:
        raise RecordingError("no recording given (empty list of paths)")
    if len(paths) == 1:
        return _open_one(paths[0])
    return ros1.open_bags(paths)


def _open_one(p: Path) -> Source:
    check_exists(p)
    head = b"" if p.is_dir() else sniff(p)
    for fmt in formats.REGISTRY:
        if fmt.claims(p, head):
            return fmt.open(p)
    suffix = p.suffix.lower()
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


__all__ = [
    "AnySource",
    "Decoder",
    "McapSource",
    "RawMessage",
    "Source",
    "TopicMeta",
    "common_msgtype",
    "default_typestore",
    "fill_missing",
    "mcap_profile",
    "open_source",
    "sniff",
]
