"""A planar 2D LiDAR: vectorised ray casting against the scan-plane slice of the world and people's
legs."""

# The scan plane sits `height` above the ground (0.35 m on the Husky), so it sees what crosses that
# plane (fence rails and posts, chair and table legs, walls, people) and never a low curb: the blind
# spot the paper blames for LiDAR-only DWA's curb collisions.

from __future__ import annotations

import math

import numpy as np

from vilam_viz.sim.config import LidarConfig
from vilam_viz.types import LaserScan2D, Pose2D

LEG_RADIUS = 0.18  # a person's two legs at scan height, as one circle


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def cast_rays(
    origin: np.ndarray,
    angles: np.ndarray,
    segments: np.ndarray,
    circles: np.ndarray,
    max_range: float,
) -> np.ndarray:
    """Distance along each world-frame angle to the first segment (S, 4) or circle (C, 3: x, y, r) hit.

    inf where nothing is hit within max_range.
    """
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    best = np.full(len(angles), np.inf)
    if len(segments):
        ax, ay = segments[:, 0] - origin[0], segments[:, 1] - origin[1]
        ex, ey = segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1]
        # keep segments that come within range of the origin
        tt = np.clip(-(ax * ex + ay * ey) / np.maximum(ex * ex + ey * ey, 1e-12), 0, 1)
        near = np.hypot(ax + tt * ex, ay + tt * ey) <= max_range
        ax, ay, ex, ey = ax[near], ay[near], ex[near], ey[near]
        if len(ax):
            ray, seg = _candidate_pairs(angles, ax, ay, ex, ey)
            rx, ry, sx, sy = dx[ray, 0], dy[ray, 0], ex[seg], ey[seg]
            denom = _cross(rx, ry, sx, sy)
            ok = np.abs(denom) > 1e-12
            den = np.where(ok, denom, 1.0)
            t = _cross(ax, ay, ex, ey)[seg] / den
            s = _cross(ax[seg], ay[seg], rx, ry) / den
            hit = ok & (t > 1e-6) & (s >= 0) & (s <= 1)
            np.minimum.at(best, ray[hit], t[hit])
    if len(circles):
        fx, fy = origin[0] - circles[:, 0], origin[1] - circles[:, 1]
        b = dx * fx[None, :] + dy * fy[None, :]  # (R, C)
        c = fx * fx + fy * fy - circles[:, 2] ** 2
        disc = b * b - c[None, :]
        ok = disc >= 0
        t = -b - np.sqrt(np.where(ok, disc, 0.0))
        t = np.where(c[None, :] < 0, 0.0, t)  # origin inside a circle
        hit = ok & (t >= 0)
        best = np.minimum(best, np.where(hit, t, np.inf).min(axis=1))
    best[best > max_range] = np.inf
    return best


# A ray from the origin can only hit a segment whose endpoints' bearings enclose the ray's angle
# on the short arc between them (the arc a segment not through the origin subtends is < pi), so
# each segment is tested against the rays inside that arc, with a margin far above rounding.
# Each (ray, segment) pair is computed with the same operations as testing every pair, and the
# minimum over a ray's hits does not depend on their order: the ranges are the same bit for bit.
_ARC_MARGIN = 1e-6  # rad
_THROUGH_ORIGIN = math.pi - 1e-3  # a segment subtending more is tested against every ray


def _candidate_pairs(
    angles: np.ndarray, ax: np.ndarray, ay: np.ndarray, ex: np.ndarray, ey: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(ray index, segment index) of every pair whose ray lies within the segment's arc."""
    wrapped = (angles + math.pi) % (2 * math.pi) - math.pi
    order = np.argsort(wrapped, kind="stable")
    sorted_w = wrapped[order]
    bx, by = ax + ex, ay + ey  # the segments' second endpoints
    start = np.arctan2(ay, ax)
    sweep = np.arctan2(ax * by - ay * bx, ax * bx + ay * by)  # signed, (-pi, pi]
    lo = start + np.minimum(sweep, 0.0) - _ARC_MARGIN
    hi = start + np.maximum(sweep, 0.0) + _ARC_MARGIN
    every = (
        (np.abs(sweep) > _THROUGH_ORIGIN) | (np.hypot(ax, ay) < 1e-9) | (np.hypot(bx, by) < 1e-9)
    )
    n, rays, segs = len(angles), [], []
    for shift in (-2 * math.pi, 0.0, 2 * math.pi):
        i0 = np.searchsorted(sorted_w, lo + shift, side="left")
        i1 = np.searchsorted(sorted_w, hi + shift, side="right")
        i0 = np.where(every, 0 if shift == 0.0 else n, i0)
        i1 = np.where(every, n, i1)
        counts = np.maximum(i1 - i0, 0)
        total = int(counts.sum())
        if not total:
            continue
        seg = np.repeat(np.arange(len(ax)), counts)
        first = np.repeat(i0 - (np.cumsum(counts) - counts), counts)
        rays.append(order[np.arange(total) + first])
        segs.append(seg)
    if not rays:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(rays), np.concatenate(segs)


class Lidar:
    """The robot's scanner; `scan(pose, people_xy)` returns a LaserScan2D in the robot frame."""

    def __init__(self, cfg: LidarConfig, segments: np.ndarray) -> None:
        self.cfg = cfg
        self.segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        self.angles = np.linspace(cfg.angle_min, cfg.angle_max, cfg.beams)
        self.increment = (cfg.angle_max - cfg.angle_min) / (cfg.beams - 1)

    def scan(
        self,
        pose: Pose2D,
        people_xy: np.ndarray,
        stamp_ns: int,
        rng: np.random.Generator | None = None,
        extra_circles: np.ndarray | None = None,
    ) -> LaserScan2D:
        """One scan from `pose` against the world, the people's legs and `extra_circles`."""
        c = self.cfg
        circles = (
            np.column_stack([people_xy, np.full(len(people_xy), LEG_RADIUS)])
            if len(people_xy)
            else np.zeros((0, 3))
        )
        if extra_circles is not None and len(extra_circles):
            circles = np.concatenate([circles, extra_circles])
        r = cast_rays(
            np.array([pose.x, pose.y]), self.angles + pose.yaw, self.segments, circles, c.range_max
        )
        if rng is not None and c.noise_std > 0:
            finite = np.isfinite(r)
            r[finite] += rng.normal(0.0, c.noise_std, int(finite.sum()))
        r[np.isfinite(r) & (r < c.range_min)] = c.range_min
        return LaserScan2D(
            stamp_ns=int(stamp_ns),
            ranges=r.astype(np.float32),
            angle_min=float(c.angle_min),
            angle_increment=float(self.increment),
            range_min=float(c.range_min),
            range_max=float(c.range_max),
        )


def beam_index(cfg: LidarConfig, angle: float) -> int:
    """Index of the beam nearest a robot-frame angle."""
    inc = (cfg.angle_max - cfg.angle_min) / (cfg.beams - 1)
    return round((math.atan2(math.sin(angle), math.cos(angle)) - cfg.angle_min) / inc)
