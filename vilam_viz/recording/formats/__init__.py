"""One module per recording format behind a small registry; `sources`, `damage` and `salvage` are
the fronts that dispatch through it (adding a format: a module here and one line below)."""

from vilam_viz.recording.formats import mcap, ros1, rosbag2
from vilam_viz.recording.formats.base import RecordingFormat, WriteTarget

# `open_source` asks them in this order whether they claim a file; their claims do not overlap
# (tests/recording/test_formats.py), so a new format's line can go anywhere.
REGISTRY: tuple[RecordingFormat, ...] = (
    ros1.FORMAT,
    rosbag2.FORMAT,
    mcap.FORMAT,
)

# What `RecordingWriter` writes, by the name its `fmt` argument takes.
WRITE_TARGETS: tuple[WriteTarget, ...] = (
    ros1.WRITE,
    rosbag2.WRITE_MCAP,
    rosbag2.WRITE_SQLITE3,
)


def by_name(name: str) -> RecordingFormat:
    """The registered format called `name` (KeyError when there is none)."""
    for fmt in REGISTRY:
        if fmt.name == name:
            return fmt
    raise KeyError(name)


__all__ = ["REGISTRY", "WRITE_TARGETS", "RecordingFormat", "WriteTarget", "by_name"]
