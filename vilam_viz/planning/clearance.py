"""Clearance from the robot's footprint to the nearest LiDAR return at every rollout pose, and the
nav2-like comfort cost of it."""

# Clearance from the robot's footprint: the distance from its rectangle to the nearest LiDAR return
# at every rollout pose, and the nav2-like comfort cost of it.
#
# nav2's inflation layer prices a costmap cell by its distance to the nearest obstacle: lethal where
# the footprint would touch it, then exp(−k·d) out to the inflation radius; its footprint critic
# takes the worst cell along the footprint's outline. Here the same is done on the scan's distance
# grid (the one the collision test builds): the distance at points spaced one grid cell apart along
# the body's outline, minimum over the outline. Poses that the grid already places farther than the
# inflation radius (plus the half-diagonal) from every return are not looked at, and poses from a
# candidate's first LiDAR hit on count as contact (0).

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vilam_viz.planning.collision import DistanceGrid, Footprint

_EVERY = 5  # outline points per group head (5 measured fastest on the benchmark scenes)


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


@dataclass(frozen=True)
class BodyOutline:
    """The body outline's points at one spacing, split into groups around every `every`-th point
    of each side (corners included), for `_outline_below`; read-only. A planner builds its own
    once (its body and grid resolution are fixed), so no step recomputes it."""

    heads: np.ndarray  # (S, 2) group heads, body frame
    member_x: np.ndarray  # (m, S) body-frame x of each group's members (padded with the head)
    member_y: np.ndarray  # (m, S) body-frame y
    gap: float  # the farthest a member lies from its head, m

    @classmethod
    def of(cls, body: Footprint, spacing: float, every: int = _EVERY) -> BodyOutline:
        """The outline of `body` at `spacing` (m) in groups of `every` points."""
        hl, hw = body.half_length, body.half_width
        ol = outline_points(hl, hw, spacing)
        nx = max(int(np.ceil(2.0 * hl / spacing)), 1)
        ny = max(int(np.ceil(2.0 * hw / spacing)), 1)
        side, inner = np.arange(nx + 1), np.arange(ny - 1)
        keep = (side % every == 0) | (side == nx)
        keep_in = (inner + 1) % every == 0
        heads = np.flatnonzero(np.concatenate([keep, keep, keep_in, keep_in]))
        d = np.hypot(*(ol[:, None, :] - ol[heads][None, :, :]).transpose(2, 0, 1))  # (K, S)
        owner = d.argmin(axis=1)
        gap = float(d[np.arange(len(ol)), owner].max())
        members = [np.flatnonzero(owner == j) for j in range(len(heads))]
        m = max(len(g) for g in members)
        table = np.array(
            [np.pad(g, (0, m - len(g)), constant_values=heads[j]) for j, g in enumerate(members)]
        )
        # (m, S), C-contiguous: gathering groups along the second axis keeps the member axis
        # outer, so the minimum over members is an elementwise one, not a short-axis reduction.
        mx, my = np.ascontiguousarray(ol[table, 0].T), np.ascontiguousarray(ol[table, 1].T)
        sub = ol[heads]
        for a in (sub, mx, my):
            a.setflags(write=False)
        return cls(sub, mx, my, gap)


def _cell_values(
    x: np.ndarray,
    y: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    grid: DistanceGrid,
) -> np.ndarray:
    """Grid nearest-cell values (float32) at body-frame offsets (ox, oy) from poses (x, y, c, s),
    all broadcast together (as DistanceGrid.lookup, without its error terms)."""
    inv = 1.0 / grid.resolution
    col = c * ox
    col -= s * oy
    col *= inv
    col += (x - grid.origin[0]) * inv
    np.rint(col, out=col)
    row = s * ox
    row += c * oy
    row *= inv
    row += (y - grid.origin[1]) * inv
    np.rint(row, out=row)
    row *= grid.distance.shape[1]
    row += col  # exact in float64: one integer conversion serves both
    out: np.ndarray = grid.distance.ravel()[row.astype(np.intp)]
    return out


def _outline_below(
    xf: np.ndarray,
    yf: np.ndarray,
    cf: np.ndarray,
    sf: np.ndarray,
    idx: np.ndarray,
    body: Footprint,
    grid: DistanceGrid,
    ceiling: np.ndarray | float,
    group_of: np.ndarray | None = None,
    outline: BodyOutline | None = None,
) -> np.ndarray:
    """(P,) min(ceiling, the grid's smallest value on the body outline) at the flat poses `idx`.

    `ceiling` is per pose, or per group when `group_of` (P,) names each pose's group: then the
    ceiling of a group is lowered to the smallest value seen at any pose of the group first (a
    candidate only needs its poses' minimum). Group heads (every `_EVERY`-th outline point) are read
    at every pose; the rest of a head's group only where the head's value, less the group's
    spread and the grid's error, falls below the ceiling: no skipped point can be lower.
    """
    if outline is None:  # a planner passes its own (built at this grid's resolution)
        outline = BodyOutline.of(body, grid.resolution)
    sub, gap = outline.heads, outline.gap
    # (S, P) layouts: reductions over the short outline axis run as elementwise minima.
    x, y, c, s = xf[idx], yf[idx], cf[idx], sf[idx]
    heads = _cell_values(x, y, c, s, sub[:, 0:1], sub[:, 1:2], grid)  # (S, P)
    upper = heads.min(axis=0).astype(np.float64)
    if group_of is None:
        top = np.minimum(upper, ceiling)
        per_pose = top
    else:
        best = np.array(ceiling, dtype=np.float64, copy=True)
        np.minimum.at(best, group_of, upper)
        per_pose = best[group_of]
        top = np.minimum(upper, per_pose)
    slack = gap + grid.resolution * np.sqrt(2.0) + 2.0 * grid._rounding
    pair = np.flatnonzero(heads < per_pose + slack)  # (head, pose) pairs that may go lower
    if pair.size:
        s_i, p_i = np.divmod(pair, len(idx))
        mx, my = outline.member_x, outline.member_y
        ox, oy = np.take(mx, s_i, axis=1), np.take(my, s_i, axis=1)  # (m, pairs), C order
        vals = _cell_values(x[p_i], y[p_i], c[p_i], s[p_i], ox, oy, grid)
        np.minimum.at(top, p_i, vals.min(axis=0).astype(np.float64))
    return top


def footprint_clearance(
    x: np.ndarray,
    y: np.ndarray,
    cos_yaw: np.ndarray,
    sin_yaw: np.ndarray,
    body: Footprint,
    grid: DistanceGrid,
    hit_step: np.ndarray,
    reach: float,
    centre_lo: np.ndarray | None = None,
    outline: BodyOutline | None = None,
) -> np.ndarray:
    """(N, T) distance from the `body` rectangle to the nearest return at each rollout pose,
    capped at `reach`, m; 0 from each candidate's `hit_step` on (N,; T = no hit).

    Read from `grid` (built around the rollouts with `reach` plus the half-diagonal to spare) at
    outline points one cell apart, so it is within the grid's error bound plus half a cell.
    Poses that the grid places farther than `reach` plus the half-diagonal from every return
    are `reach`; the others read only what can lie below the cap (`_outline_below`).
    `centre_lo` may pass in the flat lower bounds `grid.bounds(x, y)[0]` when already taken;
    `outline` the body's `BodyOutline` at the grid's resolution (None: built here).
    """
    n, t = x.shape
    before = (np.arange(t)[None, :] < hit_step[:, None]).ravel()  # poses before the first hit
    xf, yf, cf, sf = x.ravel(), y.ravel(), cos_yaw.ravel(), sin_yaw.ravel()
    lo = grid.bounds(xf, yf)[0] if centre_lo is None else centre_lo
    d = np.where(before, reach, 0.0)
    near = np.flatnonzero((lo < body.half_diagonal + reach) & before)
    if near.size:
        d[near] = _outline_below(xf, yf, cf, sf, near, body, grid, float(reach), outline=outline)
    out: np.ndarray = d.reshape(n, t)
    return out


def footprint_clearance_min(
    x: np.ndarray,
    y: np.ndarray,
    cos_yaw: np.ndarray,
    sin_yaw: np.ndarray,
    body: Footprint,
    grid: DistanceGrid,
    hit_step: np.ndarray,
    reach: float,
    centre_lo: np.ndarray | None = None,
    outline: BodyOutline | None = None,
) -> np.ndarray:
    """(N,) `footprint_clearance(...).min(axis=1)`, reading only what can hold each
    candidate's minimum; candidates that touch a return (`hit_step` < T) are 0."""
    t = x.shape[1]
    free = hit_step >= t
    out = np.where(free, reach, 0.0)
    xf, yf, cf, sf = x.ravel(), y.ravel(), cos_yaw.ravel(), sin_yaw.ravel()
    lo = grid.bounds(xf, yf)[0] if centre_lo is None else centre_lo
    near = np.flatnonzero((lo < body.half_diagonal + reach) & np.repeat(free, t))
    if near.size:
        cand = near // t
        vals = _outline_below(xf, yf, cf, sf, near, body, grid, out, group_of=cand, outline=outline)
        np.minimum.at(out, cand, vals)
    return out


def inflation_cost(clearance_m: np.ndarray, radius_m: float, scaling: float) -> np.ndarray:
    """nav2-like comfort cost of a footprint distance: 1 at contact, exp(−scaling·d) inside
    `radius_m`, 0 at or beyond it."""
    out: np.ndarray = np.where(clearance_m < radius_m, np.exp(-scaling * clearance_m), 0.0)
    return out
