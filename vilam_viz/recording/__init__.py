"""Reading and writing robot recordings (ROS 1 bags, rosbag2 sqlite3/mcap, bare MCAP)."""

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
