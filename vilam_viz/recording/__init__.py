"""Reading and writing robot recordings (ROS 1 bags, rosbag2 sqlite3/mcap, bare MCAP)."""

# The names below are imported on first use (`vilam_viz.lazy`): importing `recording.config` for a
# config does not import the bag readers (rosbags, mcap) with it.

from typing import TYPE_CHECKING

from vilam_viz.lazy import lazy_exports

if TYPE_CHECKING:
    from vilam_viz.recording.config import JoyMapping, RecordingConfig, TopicOverrides
    from vilam_viz.recording.frame import Frame, LazyImage
    from vilam_viz.recording.reader import Recording, RecordingInfo, open_recording
    from vilam_viz.recording.roles import RoleChoice
    from vilam_viz.recording.writer import FORMATS, RecordingWriter, build_message, write_frames

__all__ = [
    "FORMATS",
    "Frame",
    "JoyMapping",
    "LazyImage",
    "Recording",
    "RecordingConfig",
    "RecordingInfo",
    "RecordingWriter",
    "RoleChoice",
    "TopicOverrides",
    "build_message",
    "open_recording",
    "write_frames",
]

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        **dict.fromkeys(("JoyMapping", "RecordingConfig", "TopicOverrides"), f"{__name__}.config"),
        **dict.fromkeys(("Frame", "LazyImage"), f"{__name__}.frame"),
        **dict.fromkeys(("Recording", "RecordingInfo", "open_recording"), f"{__name__}.reader"),
        "RoleChoice": f"{__name__}.roles",
        **dict.fromkeys(
            ("FORMATS", "RecordingWriter", "build_message", "write_frames"), f"{__name__}.writer"
        ),
    },
)
