"""Synthetic Frames with known values, shared by the recording tests."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.groundtruth import GroundTruth, PersonGT
from vilam_viz.recording.frame import Frame, LazyImage
from vilam_viz.types import LaserScan2D, Pose2D, Twist2D

T0 = 1_700_000_000_000_000_000
DT = 100_000_000  # 10 Hz camera


def pose_at(i: float) -> Pose2D:
    return Pose2D(0.1 * i, 0.02 * i, 0.01 * i)


def make_frames(
    n: int = 12, size: tuple[int, int] = (48, 64), camera: bool = True
) -> Iterator[Frame]:
    """n frames at 10 Hz; image i is a gradient offset by i so frames differ; pose i = pose_at(i)."""
    cam = CameraModel.from_config(
        CameraConfig(width=size[1], height=size[0], fx=50, fy=50, cx=32, cy=24)
    )
    h, w = size
    base = (np.arange(w, dtype=np.uint8)[None, :, None] * 3).repeat(h, 0).repeat(3, 2)
    for i in range(n):
        t = T0 + i * DT
        rgb = (base + 10 * (i % 25)).astype(np.uint8)
        yield Frame(
            index=i,
            stamp_ns=t,
            image=LazyImage.from_rgb(rgb),
            camera=cam if camera else None,
            pose=pose_at(i),
            velocity=Twist2D(1.0, 0.1),
            command=Twist2D(0.5 + 0.01 * i, -0.2),
            command_stale=False,
            scan=LaserScan2D(
                t, np.linspace(1, 5, 36).astype(np.float32), -np.pi / 2, np.pi / 35, 0.1, 20.0
            ),
            goal=Pose2D(10.0, 0.0, 0.0),
            ground_truth=GroundTruth(
                t,
                "crossing",
                (0.1 * i, 0.0, 0.0),
                (1.0, 0.0),
                (10.0, 0.0),
                people=[PersonGT(1, 3.0, 1.0, -0.5, 0.0, 0.3)],
            ),
        )
