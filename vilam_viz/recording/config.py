"""How a recording is read: topic-role overrides, the Joy axis mapping, alignment limits, camera mount."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from pydantic import Field, field_validator

from vilam_viz.camera import CameraConfig
from vilam_viz.config import StrictModel
from vilam_viz.recording.topics import Role


class TopicOverrides(StrictModel):
    """Topic to use for each role; unset roles are detected from names and types."""

    image: str | None = Field(None, description="colour camera topic (CompressedImage or Image)")
    camera_info: str | None = Field(None, description="CameraInfo of that camera")
    odometry: str | None = Field(None, description="Odometry topic for pose and velocity")
    command: str | None = Field(None, description="human command: Twist, TwistStamped or Joy")
    scan: str | None = Field(
        None, description="2D LiDAR LaserScan topic, or a PointCloud2 to derive the scan from"
    )
    imu: str | None = Field(None, description="Imu topic")
    goal: str | None = Field(None, description="goal PoseStamped topic")
    ground_truth: str | None = Field(
        None, description="simulator ground truth (std_msgs/String JSON)"
    )


class JoyMapping(StrictModel):
    """Joystick axes to (v, ω); the defaults are SCAND's: v = −1.6·axes[4], ω = −(π/2)·axes[0]."""

    v_axis: int = Field(4, ge=0, description="Joy axis index driving forward speed")
    v_scale: float = Field(-1.6, description="m/s per unit of the speed axis")
    w_axis: int = Field(0, ge=0, description="Joy axis index driving turn rate")
    w_scale: float = Field(-math.pi / 2, description="rad/s per unit of the turn axis")
    deadman_button: int | None = Field(
        None, ge=0, description="button that must be held for a non-zero command (None: none)"
    )


class CloudScanConfig(StrictModel):
    """A 2D scan derived from a 3D LiDAR's PointCloud2 when the recording has no LaserScan, as
    ROS's `pointcloud_to_laserscan` does: points into `target_frame`, a height band, the
    nearest point per beam. Defaults: pointcloud_to_laserscan's angles and 1° beams, a band and
    range limits for a Husky-sized robot (documented in docs/recordings.md)."""

    enabled: bool = Field(
        True, description="derive a scan from a PointCloud2 topic when there is no LaserScan"
    )
    target_frame: str = Field(
        "base_link", description="the robot frame the points are moved into (tf, else mount)"
    )
    min_height: float = Field(
        0.1, description="lowest point kept, m above target_frame (leaves out the ground)"
    )
    max_height: float = Field(1.5, description="highest point kept, m above target_frame")
    angle_min: float = Field(-math.pi, ge=-math.pi, le=math.pi, description="first beam, rad")
    angle_max: float = Field(math.pi, ge=-math.pi, le=math.pi, description="last beam, rad")
    angle_increment: float = Field(math.pi / 180, gt=0, description="beam spacing, rad")
    range_min: float = Field(
        0.3, ge=0, description="nearer points are left out (hits on the robot's own body), m"
    )
    range_max: float = Field(30.0, gt=0, description="farther points are left out, m")
    use_inf: bool = Field(
        True, description="a beam without a point is inf (else range_max + inf_epsilon)"
    )
    inf_epsilon: float = Field(1.0, ge=0, description="see use_inf, m")
    use_tf: bool = Field(
        True, description="take the LiDAR's pose from the recording's /tf_static or /tf first"
    )
    mount: list[float] = Field(
        default_factory=lambda: [0.0, 0.0, 0.6, 0.0, 0.0, 0.0],
        min_length=6,
        max_length=6,
        description="the LiDAR's pose in target_frame when tf has none: x, y, z (m), roll, "
        "pitch, yaw (rad)",
    )


class RecordingConfig(StrictModel):
    """Reading a recording into a Frame stream aligned to the colour camera."""

    topics: TopicOverrides = Field(default_factory=TopicOverrides)
    disabled_roles: list[Role] = Field(
        default_factory=list, description="roles never filled, even when a topic matches"
    )
    required_roles: list[Role] = Field(
        default_factory=lambda: list[Role](["image"]),
        description="roles frames() needs; a recording without them is a RecordingError",
    )
    joy: JoyMapping = Field(default_factory=JoyMapping)
    command_stale_s: float = Field(
        0.5, gt=0, description="a held command older than this is marked stale, s"
    )
    odom_max_gap_s: float = Field(
        0.5, gt=0, description="interpolate pose only between odometry samples this close, s"
    )
    odom_nearest_s: float = Field(
        0.05, ge=0, description="otherwise use the nearest odometry sample within this, s"
    )
    scan_window_s: float | None = Field(
        None, gt=0, description="nearest scan within this, s (None: one scan period)"
    )
    ground_truth_window_s: float = Field(
        0.05, ge=0, description="nearest ground-truth record within this, s"
    )
    stamp_tolerance_s: float = Field(
        1.0,
        gt=0,
        description="header stamps further than this from the usual log delay are ignored, s",
    )
    reorder_slack_s: float = Field(
        0.25, ge=0, description="how long past a frame to wait for late messages, s"
    )
    camera: CameraConfig = Field(
        default_factory=CameraConfig,
        description="camera mount (always) and intrinsics (only when there is no CameraInfo and "
        "the image has this size); a path to a camera YAML is read in its place",
    )
    derive_command: bool = Field(
        True,
        description="without a command topic, take the human command from the odometry twist "
        "(what the teleoperated robot did); every run says so in its inputs statement",
    )
    cloud_scan: CloudScanConfig = Field(
        default_factory=CloudScanConfig,
        description="deriving the 2D scan from a 3D LiDAR (PointCloud2) when there is no LaserScan",
    )
    require_camera: bool = Field(
        True,
        description="refuse frames whose intrinsics are unknown (no CameraInfo and an image size "
        "other than camera.width × camera.height) rather than guess them",
    )

    @field_validator("camera", mode="before")
    @classmethod
    def _camera_file(cls, value: Any) -> Any:
        """`camera: my_camera.yaml` (or `--set recording.camera=FILE`) reads that camera YAML."""
        if isinstance(value, str | Path):
            from vilam_viz.config import read_yaml, resolve_path

            data = read_yaml(resolve_path(Path(value)) or Path(value))
            return data.get("camera", data) if isinstance(data.get("camera"), dict) else data
        return value
