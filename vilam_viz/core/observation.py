"""What the method stack sees at one instant (from a recorded Frame or a SimEnv step)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.errors import ReplayError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.planning import goal_in_robot_frame
from vilam_viz.types import LaserScan2D, Twist2D

if TYPE_CHECKING:
    from vilam_viz.recording.frame import Frame

__all__ = ["Observation", "recorded_goal"]


@dataclass(frozen=True)
class Observation:
    """What the stack needs at one instant: a recorded Frame or a SimEnv observation."""

    stamp_ns: int
    rgb: np.ndarray  # (H, W, 3) uint8, decoded once by the caller
    camera: CameraModel
    goal: np.ndarray  # (2,) robot frame, m
    velocity: Twist2D  # current (odometry) velocity: the dynamic window's centre
    scan: LaserScan2D | np.ndarray | None = None
    ground_truth: GroundTruth | None = None  # synthetic runs only (the oracle reads it)
    recording_id: str = ""  # keys the models' history cache and the annotation lookup

    @classmethod
    def from_frame(
        cls,
        frame: Frame,
        goal: np.ndarray | None = None,
        rgb: np.ndarray | None = None,
        *,
        fallback_distance: float = 3.0,
    ) -> Observation:
        """From a Frame; `goal` (robot frame) defaults to the recorded goal, else straight ahead."""
        if frame.camera is None:
            raise ReplayError(f"frame {frame.index}: no camera model (CameraInfo or config)")
        if goal is None:
            goal = recorded_goal(frame)
        if goal is None:
            goal = np.array([fallback_distance, 0.0])
        return cls(
            stamp_ns=frame.stamp_ns,
            rgb=frame.image.rgb() if rgb is None else rgb,
            camera=frame.camera,
            goal=np.asarray(goal, dtype=np.float64).reshape(2),
            velocity=frame.velocity or Twist2D(0.0, 0.0),
            scan=frame.scan,
            ground_truth=frame.ground_truth,
            recording_id=frame.recording_id,
        )


def recorded_goal(frame: Frame) -> np.ndarray | None:
    """The frame's goal topic in the robot frame at the frame's pose (None without either)."""
    if frame.goal is None or frame.pose is None:
        return None
    return goal_in_robot_frame((frame.goal.x, frame.goal.y), frame.pose)
