"""The Frame: everything known at one camera image, aligned to its timestamp."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.recording.images import ImageDecodeError, decode_compressed
from vilam_viz.types import LaserScan2D, Pose2D, Twist2D

__all__ = ["Frame", "ImageDecodeError", "LazyImage"]


@dataclass
class LazyImage:
    """An image kept in its recorded encoding and decoded to RGB uint8 (H×W×3) on first use.

    `encoded` holds JPEG/PNG/QOI/WebP bytes for CompressedImage (so Rerun can log JPEG
    unchanged); raw Image messages arrive already decoded in `_rgb`.
    """

    encoded: bytes | None = None
    format: Literal["jpeg", "png", "qoi", "webp", "raw"] = "jpeg"
    _rgb: np.ndarray | None = field(default=None, repr=False)
    origin: str = ""  # where the bytes came from (file, topic, time), for error messages
    offset: int = 0  # where the image starts in `encoded` (compressedDepth has a 12-byte header)

    @classmethod
    def from_rgb(cls, rgb: np.ndarray) -> LazyImage:
        """An image that already holds its RGB pixels (no encoded bytes)."""
        return cls(encoded=None, format="raw", _rgb=np.ascontiguousarray(rgb, dtype=np.uint8))

    def rgb(self) -> np.ndarray:
        """RGB uint8 H×W×3; an ImageDecodeError (a RecordingError) names file, topic and time."""
        if self._rgb is None:
            if self.encoded is None or self.format == "raw":
                where = f"{self.origin}: " if self.origin else ""
                raise ImageDecodeError(f"{where}LazyImage has neither bytes nor pixels")
            self._rgb = decode_compressed(self.encoded, self.format, self.origin, self.offset)
        return self._rgb

    def encoded_only(self) -> LazyImage:
        """This image without its decoded pixels where its bytes can decode them again (`rgb`:
        the same pixels); itself when it has none or is raw (to pickle it small)."""
        if self._rgb is None or self.encoded is None or self.format == "raw":
            return self
        return replace(self, _rgb=None)


@dataclass(frozen=True)
class Frame:
    """One camera frame with the robot state and the human's command aligned to it."""

    index: int  # 0-based position in the stream
    stamp_ns: int  # the image's time (header stamp when sane, else log time)
    image: LazyImage
    camera: CameraModel | None = None
    pose: Pose2D | None = None  # odometry pose, interpolated to stamp_ns
    velocity: Twist2D | None = None  # odometry twist, interpolated
    command: Twist2D | None = None  # the human command held at stamp_ns
    command_stale: bool = True  # True when there is no command or it is older than the limit
    # where `command` comes from: the command topic, or the odometry twist when there is none
    # (what the robot did under teleoperation; `recording.derive_command`), or nowhere
    command_source: Literal["recorded", "odometry", "none"] = "recorded"
    scan: LaserScan2D | None = None
    goal: Pose2D | None = None
    ground_truth: GroundTruth | None = None  # only in synthetic recordings
    recording_id: str = ""  # stable id of the source recording (used as cache key)
