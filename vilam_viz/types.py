"""Small immutable records shared across stages (REP-103 units: m, rad, m/s, rad/s, int ns)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class Pose2D(NamedTuple):
    """Planar pose in a fixed (odometry or world) frame."""

    x: float
    y: float
    yaw: float


class Twist2D(NamedTuple):
    """Unicycle velocity command or measurement."""

    v: float
    w: float


@dataclass(frozen=True)
class LaserScan2D:
    """A planar scan; `points()` gives the hits in the scan frame (assumed at the robot origin)."""

    stamp_ns: int
    ranges: np.ndarray  # (N,) float32, m; inf or nan for no return
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float

    @property
    def angles(self) -> np.ndarray:
        """(N,) the angle of each range, rad."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))

    def points(self) -> np.ndarray:
        """(M, 2) xy of valid returns (range_min <= r <= range_max), read-only: computed once per
        scan (a replay frame's four planners and its Rerun sink each ask for them)."""
        pts: np.ndarray | None = self.__dict__.get("_points")
        if pts is None:
            r = np.asarray(self.ranges, dtype=np.float64)
            ok = np.isfinite(r) & (r >= self.range_min) & (r <= self.range_max)
            a = self.angles[ok]
            pts = np.stack([r[ok] * np.cos(a), r[ok] * np.sin(a)], axis=-1)
            pts.setflags(write=False)
            object.__setattr__(self, "_points", pts)  # a cache, not a field (eq, repr unchanged)
        return pts
