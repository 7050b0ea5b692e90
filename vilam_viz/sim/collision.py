"""Exact collision tests of the robot's rectangular footprint against convex footprints and people's discs."""

from __future__ import annotations

import math

import numpy as np

from vilam_viz.geometry import to_robot_frame
from vilam_viz.types import Pose2D


def footprint(pose: Pose2D, length: float, width: float) -> np.ndarray:
    """(4, 2) CCW corners of the robot footprint (centred on the robot origin) in the world."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([pose.x, pose.y])


def _axes(poly: np.ndarray) -> np.ndarray:
    e = np.roll(poly, -1, axis=0) - poly
    n = np.column_stack([-e[:, 1], e[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def rect_circle_distance(
    pose: Pose2D, length: float, width: float, centres: np.ndarray
) -> np.ndarray:
    """Distance from each centre (N, 2) to the robot rectangle (0 inside)."""
    local = to_robot_frame(np.asarray(centres, dtype=np.float64).reshape(-1, 2), pose)
    lx, ly = local[:, 0], local[:, 1]
    ex = np.maximum(np.abs(lx) - 0.5 * length, 0.0)
    ey = np.maximum(np.abs(ly) - 0.5 * width, 0.0)
    return np.hypot(ex, ey)


class StaticCollider:
    """Broad phase (axis-aligned boxes) plus the exact SAT test, over a fixed set of convex footprints."""

    def __init__(self, polygons: list[np.ndarray], kinds: list[str]) -> None:
        self.polygons = [np.asarray(p, dtype=np.float64) for p in polygons]
        self.kinds = kinds
        self.axes = [_axes(p) for p in self.polygons]
        self.lo = np.array([p.min(axis=0) for p in self.polygons]).reshape(-1, 2)
        self.hi = np.array([p.max(axis=0) for p in self.polygons]).reshape(-1, 2)

    def hit(self, pose: Pose2D, length: float, width: float) -> str | None:
        """The kind of the first footprint the robot overlaps ("curb" or "obstacle"), or None."""
        if not len(self.polygons):
            return None
        fp = footprint(pose, length, width)
        flo, fhi = fp.min(axis=0), fp.max(axis=0)
        near = np.all((self.lo <= fhi) & (self.hi >= flo), axis=1)
        if not near.any():
            return None
        fax = _axes(fp)
        found: str | None = None
        for i in np.flatnonzero(near):
            poly = self.polygons[i]
            if _separated(fp, poly, fax) or _separated(fp, poly, self.axes[i]):
                continue
            if self.kinds[i] != "curb":
                return "obstacle"
            found = "curb"
        return found


def _separated(a: np.ndarray, b: np.ndarray, axes: np.ndarray) -> bool:
    pa, pb = a @ axes.T, b @ axes.T
    return bool(np.any((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))))
