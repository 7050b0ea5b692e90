"""Shared geometry: image/map sizes by name (`Size`), robot/world frame transforms, map resizing."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vilam_viz.types import Pose2D

__all__ = [
    "PoseLike",
    "ResizeMethod",
    "Size",
    "clip_polygon",
    "fit_long_side",
    "pose_xyyaw",
    "resize_map",
    "robot_frame_xy",
    "rotate_to_robot",
    "to_robot_frame",
    "to_robot_frames",
    "to_world_frame",
]

PoseLike = Sequence[float] | np.ndarray  # (x, y, yaw): a Pose2D, a tuple or a (3,) array
ResizeMethod = Literal["auto", "linear", "area"]


@dataclass(frozen=True, kw_only=True)
class Size:
    """A width and a height in pixels, always given by name (never a bare `(w, h)` or `(h, w)`)."""

    width: int
    height: int

    @classmethod
    def of(cls, array: np.ndarray) -> Size:
        """The size of an image or map array (rows are the height)."""
        return cls(width=int(array.shape[1]), height=int(array.shape[0]))

    @property
    def hw(self) -> tuple[int, int]:
        """(height, width): numpy's shape order."""
        return (self.height, self.width)

    @property
    def wh(self) -> tuple[int, int]:
        """(width, height): OpenCV's `dsize` order."""
        return (self.width, self.height)


def fit_long_side(size: Size, side: int, *, minimum: int = 1) -> Size:
    """`size` scaled so that its long side is `side` (aspect kept, each side at least `minimum`)."""
    f = side / max(size.width, size.height)
    return Size(
        width=max(minimum, round(size.width * f)), height=max(minimum, round(size.height * f))
    )


def resize_map(
    a: np.ndarray,
    size: Size,
    *,
    method: ResizeMethod = "auto",
    dtype: type[np.floating] = np.float32,
) -> np.ndarray:
    """A 2-D map resized to `size` (a no-op at that size): bilinear, area-averaged, or 'auto'
    (area when shrinking both sides, else bilinear)."""
    m = np.asarray(a, dtype=dtype)
    if m.ndim != 2:
        raise ValueError(f"maps must be 2-D (h, w); got shape {m.shape}")
    if m.shape == size.hw:
        return m
    if method == "auto":
        method = "area" if size.height <= m.shape[0] and size.width <= m.shape[1] else "linear"
    import cv2  # here: a worker builds its model stack without importing OpenCV

    interp = cv2.INTER_AREA if method == "area" else cv2.INTER_LINEAR
    return np.asarray(cv2.resize(m, size.wh, interpolation=interp), dtype=dtype)


def pose_xyyaw(pose: PoseLike) -> tuple[float, float, float]:
    """(x, y, yaw) as floats from a Pose2D, a sequence or a (3,) array."""
    if isinstance(pose, Pose2D):  # its fields as floats, without an array round trip
        return float(pose.x), float(pose.y), float(pose.yaw)
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
    return x, y, yaw


def robot_frame_xy(
    xy: np.ndarray | Sequence[float], pose: PoseLike
) -> tuple[np.ndarray, np.ndarray]:
    """`to_robot_frame`'s x and y as two arrays (...,), for callers that use them apart."""
    x, y, yaw = pose_xyyaw(pose)
    return _rotated(np.asarray(xy, dtype=np.float64) - (x, y), yaw)


def to_robot_frame(xy: np.ndarray | Sequence[float], pose: PoseLike) -> np.ndarray:
    """World-frame points (..., 2) in the frame of a robot at `pose` (REP-103: x fwd, y left)."""
    return np.stack(robot_frame_xy(xy, pose), axis=-1)


def to_robot_frames(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """World-frame points (..., T, 2), each row in the robot frame of its pose (..., 3)."""
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    d = points - poses[..., None, :2]
    return np.stack(
        [
            d[..., 0] * c[..., None] + d[..., 1] * s[..., None],
            -d[..., 0] * s[..., None] + d[..., 1] * c[..., None],
        ],
        axis=-1,
    )


def _rotated(d: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(yaw), np.sin(yaw)
    return c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]


def rotate_to_robot(v: np.ndarray, yaw: float) -> np.ndarray:
    """World-frame vectors (..., 2) (velocities, directions) in a robot frame of heading `yaw`."""
    return np.stack(_rotated(np.asarray(v, dtype=np.float64), yaw), axis=-1)


def to_world_frame(xy: np.ndarray | Sequence[float], pose: PoseLike) -> np.ndarray:
    """Robot-frame points (..., 2) of a robot at `pose` in the world frame."""
    x, y, yaw = pose_xyyaw(pose)
    p = np.asarray(xy, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([x + c * p[..., 0] - s * p[..., 1], y + s * p[..., 0] + c * p[..., 1]], axis=-1)


def clip_polygon(poly: np.ndarray, level: np.ndarray, at: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a polygon (K, D) to the half-space where a per-vertex level
    that is linear in position (`level`, (K,): a coordinate, or normal·p − offset) is >= `at`.

    Returns the clipped vertices (K', D), empty (0, D) when nothing is left. One half-space of a
    few vertices: a plain loop (a polygon library's call costs more than the clip itself), over
    Python floats when both are float64 (the same IEEE operations, several times faster than on
    numpy scalars; the result is bit for bit the same).
    """
    level = np.asarray(level)
    if poly.dtype == np.float64 and level.dtype == np.float64:
        return _clip_floats(poly.tolist(), level.tolist(), float(at), poly.shape[1])
    out = []
    k = len(poly)
    for i in range(k):
        j = (i + 1) % k
        inside_i, inside_j = level[i] >= at, level[j] >= at
        if inside_i:
            out.append(poly[i])
        if inside_i != inside_j:
            t = (at - level[i]) / (level[j] - level[i])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out) if out else np.zeros((0, poly.shape[1]))


def _clip_floats(poly: list[list[float]], level: list[float], at: float, dim: int) -> np.ndarray:
    """`clip_polygon` over lists of Python floats (float64 in, float64 out)."""
    out: list[list[float]] = []
    k = len(poly)
    for i in range(k):
        j = (i + 1) % k
        li, lj = level[i], level[j]
        inside_i, inside_j = li >= at, lj >= at
        pi = poly[i]
        if inside_i:
            out.append(pi)
        if inside_i != inside_j:
            t = (at - li) / (lj - li)
            pj = poly[j]
            out.append([a + t * (b - a) for a, b in zip(pi, pj, strict=True)])
    return np.array(out, dtype=np.float64) if out else np.zeros((0, dim))
