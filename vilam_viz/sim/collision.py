"""Exact collision tests of the robot's rectangular footprint against convex footprints and people's discs."""

from __future__ import annotations

import math

import numpy as np

from vilam_viz.geometry import robot_frame_xy
from vilam_viz.types import Pose2D

_FREE_PAD = 0.5  # how far beyond the robot a remembered obstacle-free square reaches, m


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
    lx, ly = robot_frame_xy(np.asarray(centres, dtype=np.float64).reshape(-1, 2), pose)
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
        self._free: tuple[float, float, float] | None = None  # (x, y, half size) of an empty box

    def hit(self, pose: Pose2D, length: float, width: float) -> str | None:
        """The kind of the first footprint the robot overlaps ("curb" or "obstacle"), or None.

        A square that no footprint's box touches is remembered: while the robot's circumscribed
        square (plus 1 µm) stays inside it, no footprint's box meets the robot's either, which is
        the answer the broad phase would give (None), found without it."""
        if not len(self.polygons):
            return None
        reach = 0.5 * math.hypot(length, width) + 1e-6
        free = self._free
        if (
            free is not None
            and abs(pose.x - free[0]) <= free[2] - reach
            and abs(pose.y - free[1]) <= free[2] - reach
        ):
            return None
        fp = footprint(pose, length, width)
        flo, fhi = fp.min(axis=0), fp.max(axis=0)
        near = np.all((self.lo <= fhi) & (self.hi >= flo), axis=1)
        if not near.any():
            self._remember_free(pose.x, pose.y, reach + _FREE_PAD)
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

    def _remember_free(self, x: float, y: float, half: float) -> None:
        """Keep the square of half size `half` round (x, y) if no footprint's box touches it."""
        lo = np.array([x - half, y - half])
        hi = np.array([x + half, y + half])
        touch = np.all((self.lo <= hi) & (self.hi >= lo), axis=1)
        self._free = None if touch.any() else (x, y, half)


def _separated(a: np.ndarray, b: np.ndarray, axes: np.ndarray) -> bool:
    pa, pb = a @ axes.T, b @ axes.T
    return bool(np.any((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))))
