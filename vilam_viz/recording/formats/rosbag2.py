"""rosbag2 recordings read with rosbags: folders with metadata.yaml (sqlite3 or mcap storage),
bare .db3 files and ROS 2 profile .mcap files, and their storage files counted directly."""

# A metadata.yaml that disagrees with its storage (renamed topic, wrong type) makes rosbags yield
# nothing for those messages without an error, so `inspect --verify` also counts the storage
# files (sqlite3 tables, MCAP records) straight. rosbag2 has no walk or salvage of its own: the
# MCAP format's walk runs over its .mcap storage files.

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

import vilam_viz.recording.formats.mcap as mcap
from vilam_viz.errors import RecordingError
from vilam_viz.recording.formats.anyreader import STORAGE_SUFFIXES, AnySource
from vilam_viz.recording.formats.base import (
    RecordingFormat,
    RecordingOrder,
    Source,
    WriteTarget,
    sniff,
)
from vilam_viz.recording.topics import normalize_msgtype

SQLITE_MAGIC = b"SQLite format 3\x00"


class Rosbag2Source(AnySource):
    """A rosbag2 folder, a bare .db3 or a ROS 2 profile .mcap, read with rosbags' AnyReader."""

    walk = staticmethod(mcap.structure_problems)  # over .mcap storage files; others give []

    def recording_order(self, topics: list[str]) -> RecordingOrder | None:
        """Per topic and storage file, the log times in recording order: sqlite3 row ids, MCAP
        file order."""
        out: RecordingOrder = {t: [] for t in topics}
        for f in [f for f in self.paths if f.suffix in (".db3", ".mcap")]:
            if f.suffix == ".db3":
                con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
                try:
                    for topic in topics:
                        rows = con.execute(
                            "SELECT messages.timestamp FROM messages JOIN topics ON "
                            "messages.topic_id = topics.id WHERE topics.name = ? "
                            "ORDER BY messages.id",
                            (topic,),
                        ).fetchall()
                        out[topic].append((f.name, np.array([r[0] for r in rows], dtype=np.int64)))
                finally:
                    con.close()
            else:
                for topic, ts in mcap.log_times(f, topics).items():
                    out[topic].append((f.name, ts))
        return out

    def storage_counts(self) -> dict[str, tuple[int, str]] | None:
        """Per-topic (count, type) read straight from a folder's storage files (None for a
        bare file: it has no metadata.yaml to disagree with)."""
        if not self.path.is_dir():
            return None
        counts: dict[str, tuple[int, str]] = {}
        for f in self.paths:
            if f.suffix == ".db3":
                con = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
                try:
                    rows = con.execute(
                        "SELECT topics.name, topics.type, COUNT(messages.id) FROM topics "
                        "LEFT JOIN messages ON messages.topic_id = topics.id GROUP BY topics.id"
                    ).fetchall()
                finally:
                    con.close()
                for name, typ, n in rows:
                    prev = counts.get(name, (0, ""))
                    counts[name] = (prev[0] + int(n), normalize_msgtype(typ))
            elif f.suffix == ".mcap":
                mcap.count_records(f, counts)
        return counts


def claims(path: Path, head: bytes) -> bool:
    """A folder, a ROS 2 profile .mcap (rosbags reads it) or a sqlite3 file not named .bag."""
    if path.is_dir():
        return True
    # a sqlite3 file named .bag is the ROS 1 format's, which says it is not a ROS 1 bag
    sqlite = head.startswith(SQLITE_MAGIC) and path.suffix.lower() != ".bag"
    return mcap.is_ros2_mcap(path, head) or sqlite


def open_rosbag2(p: Path) -> Source:
    """A rosbag2 folder (checked against its metadata.yaml) or a bare storage file."""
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
        storage, files = read_metadata(meta)
        missing = [f for f in files if not (p / f).exists()]
        if missing:
            raise RecordingError(
                f"{p}: metadata.yaml lists {len(missing)} of {len(files)} storage files that do not "
                f"exist (first: {missing[0]})"
            )
        return Rosbag2Source([p], p, f"rosbag2 folder ({storage})")
    if sniff(p).startswith(mcap.MAGIC):
        return Rosbag2Source([p], p, "mcap (ros2 profile)")
    if p.suffix.lower() != ".db3":
        raise RecordingError(
            f"{p}: this is a sqlite3 rosbag2 file; give it a .db3 suffix to open it"
        )
    return Rosbag2Source([p], p, "sqlite3 (.db3 without metadata.yaml)")


def read_metadata(meta: Path) -> tuple[str, list[str]]:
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


FORMAT = RecordingFormat("rosbag2", claims, open_rosbag2)


def _check_mcap_path(path: Path) -> None:
    if path.suffix.lower() in {".bag", ".db3"}:
        raise RecordingError(f"{path}: a ros2-mcap recording is a folder or a .mcap file")


def _check_sqlite3_path(path: Path) -> None:
    if path.suffix.lower() in {".bag", ".mcap"}:
        raise RecordingError(f"{path}: a ros2-sqlite3 recording is a folder or a .db3 file")


def _open_writer(mcap_storage: bool, inner: Path, compression: str) -> Any:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if mcap_storage else StoragePlugin.SQLITE3
    writer = Writer(inner, version=9, storage_plugin=plugin)
    if compression == "zstd":  # MCAP compresses its chunks, sqlite3 each message
        mode = CompressionMode.STORAGE if mcap_storage else CompressionMode.MESSAGE
        writer.set_compression(mode, CompressionFormat.ZSTD)
    return writer


WRITE_MCAP = WriteTarget(
    "ros2-mcap",
    False,
    ("none", "zstd"),
    _check_mcap_path,
    ".mcap",
    lambda inner, compression, _chunk: _open_writer(True, inner, compression),
)
WRITE_SQLITE3 = WriteTarget(
    "ros2-sqlite3",
    False,
    ("none", "zstd"),
    _check_sqlite3_path,
    ".db3",
    lambda inner, compression, _chunk: _open_writer(False, inner, compression),
)
