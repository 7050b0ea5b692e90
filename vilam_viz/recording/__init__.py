"""Reading and writing robot recordings (ROS 1 bags, rosbag2 sqlite3/mcap, bare MCAP)."""

from vilam_viz.recording.frame import Frame, LazyImage
from vilam_viz.recording.writer import FORMATS, RecordingWriter, build_message, write_frames

__all__ = ["FORMATS", "Frame", "LazyImage", "RecordingWriter", "build_message", "write_frames"]
