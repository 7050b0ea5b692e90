"""Clearance from the robot's footprint: the distance from its rectangle to the nearest LiDAR
return at every rollout pose, and the nav2-like comfort cost of it.

nav2's inflation layer prices a costmap cell by its distance to the nearest obstacle: lethal
where the footprint would touch it, then exp(−k·d) out to the inflation radius; its footprint
critic takes the worst cell along the footprint's outline. Here the same is done on the scan's
distance grid (the one the collision test builds): the distance at points spaced one grid cell
apart along the body's outline, minimum over the outline. Poses that the grid already places
farther than the inflation radius (plus the half-diagonal) from every return are not looked at,
and poses from a candidate's first LiDAR hit on count as contact (0).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from vilam_viz.planning.collision import DistanceGrid, Footprint


@lru_cache(maxsize=8)
def outline_points(half_length: float, half_width: float, spacing: float) -> np.ndarray:
    """(K, 2) body-frame points around the rectangle's outline, at most `spacing` apart
    (the four corners included)."""
    nx = max(int(np.ceil(2.0 * half_length / spacing)), 1)
    ny = max(int(np.ceil(2.0 * half_width / spacing)), 1)
    xs = np.linspace(-half_length, half_length, nx + 1)
    ys = np.linspace(-half_width, half_width, ny + 1)[1:-1]
    pts = np.concatenate(
        [
            np.stack([xs, np.full_like(xs, half_width)], 1),
            np.stack([xs, np.full_like(xs, -half_width)], 1),
            np.stack([np.full_like(ys, half_length), ys], 1),
            np.stack([np.full_like(ys, -half_length), ys], 1),
        ]
    )
    pts.setflags(write=False)
    return pts


def footprint_clearance(
    x: np.ndarray,
    y: np.ndarray,
    cos_yaw: np.ndarray,
    sin_yaw: np.ndarray,
    body: Footprint,
    grid: DistanceGrid,
    hit_step: np.ndarray,
    reach: float,
) -> np.ndarray:
    """(N, T) distance from the `body` rectangle to the nearest return at each rollout pose,
    capped at `reach`, m; 0 from each candidate's `hit_step` on (N,; T = no hit).

    Read from `grid` (built around the rollouts with `reach` plus the half-diagonal to spare) at
    outline points one cell apart, so it is within the grid's error bound plus half a cell.
    """
    n, t = x.shape
    before = np.arange(t)[None, :] < hit_step[:, None]  # (N, T) poses before the first hit
    xf, yf = x.ravel(), y.ravel()
    lo, _ = grid.bounds(xf, yf)
    near = np.flatnonzero((lo < body.half_diagonal + reach) & before.ravel())
    d = np.where(before.ravel(), reach, 0.0)
    if near.size:
        ol = outline_points(body.half_length, body.half_width, grid.resolution)
        c, s = cos_yaw.ravel()[near][:, None], sin_yaw.ravel()[near][:, None]
        ox, oy = ol[None, :, 0], ol[None, :, 1]
        # Nearest-cell look-up (as DistanceGrid.lookup, without its error terms: not needed here).
        inv = 1.0 / grid.resolution
        cx = (xf[near] - grid.origin[0]) * inv
        cy = (yf[near] - grid.origin[1]) * inv
        col = np.rint(cx[:, None] + (c * ox - s * oy) * inv).astype(np.int64)
        row = np.rint(cy[:, None] + (s * ox + c * oy) * inv).astype(np.int64)
        row *= grid.distance.shape[1]
        row += col
        dist = grid.distance.ravel()[row]  # (P', K) float32
        d[near] = np.minimum(dist.min(axis=1).astype(np.float64), reach)  # the cap exact
    out: np.ndarray = d.reshape(n, t)
    return out


def inflation_cost(clearance_m: np.ndarray, radius_m: float, scaling: float) -> np.ndarray:
    """nav2-like comfort cost of a footprint distance: 1 at contact, exp(−scaling·d) inside
    `radius_m`, 0 at or beyond it."""
    out: np.ndarray = np.where(clearance_m < radius_m, np.exp(-scaling * clearance_m), 0.0)
    return out
