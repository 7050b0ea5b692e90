"""LiDAR admissibility: which rollout poses put a scan point inside the (inflated) footprint."""

# The exact test (point inside the footprint rectangle at a pose) costs poses × points, about 5 M
# pairs for 231 candidates × 30 steps × 720 beams, far too slow for a 2 ms plan. A Euclidean
# distance grid of the scan (OpenCV's exact distance transform; rewriting an EDT would repeat its
# job; for a handful of points, a table of squared cell offsets stamped per point gives the same
# grid several times cheaper) decides almost every pose from one look-up with rigorous error
# bounds: the pose centre (open space, deep contact). Only the thin band in between, and only
# before a candidate's first certain hit, gets the exact test, so the answer is exactly the
# rectangle test's at any grid resolution while the cost stays near the grid's. (The footprint's
# covering discs set how far the grid reaches, `Footprint.extent`.)

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from vilam_viz.errors import PlanningError
from vilam_viz.robot import RobotConfig

_MAX_GRID_CELLS = 4_000_000
_HALF_DIAG = float(np.sqrt(0.5))  # a point's snap to its cell centre, in cells
_F32_SLACK = 1e-6  # relative rounding of the float32 distance transform (far above float32 eps)
_EXACT_CHUNK = 256  # consecutive poses per exact-test chunk (nearby, so few points each)
_DENSE_PAIRS = 8192  # up to this many pose × point pairs the exact test takes them in one block
# Up to this many occupied cells the grid is the minimum of each cell's squared-offset table
# instead of OpenCV's transform (about 7 us a point against ~200 us on a 125 × 107 grid, whatever
# the points; the two cross near 28 points).
_STAMP_POINTS = 20
_STAMP_SIDE = 512  # largest grid side stamped (a table of 1023² int32, 4 MB; exact in float32)


@dataclass(frozen=True)
class DistanceGrid:
    """Distance from each cell centre to the nearest occupied cell centre, over an xy box.

    Cell (r, c) has its centre at origin + (c, r)·resolution (rows along y). For any position p in
    the box, the value at its nearest cell is within `error_bound` of the true distance to the
    nearest point: both p and each point move at most resolution/√2 when snapped to a centre.
    Look-ups assume positions inside the box (the planner builds the box around its rollouts).
    """

    distance: np.ndarray  # (rows, cols) float32, m; inf where the grid holds no point
    origin: np.ndarray  # (2,) xy of cell (0, 0)'s centre, m
    resolution: float

    @classmethod
    def build(
        cls,
        points: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        resolution: float,
        offsets: OffsetTable | None = None,
    ) -> DistanceGrid:
        """Rasterise (M, 2) points into the box [lo, hi] and take the exact Euclidean transform
        (stamped from a squared-offset table when few cells are occupied: the same values;
        `offsets`: the caller's kept table, None computes one of this grid's size)."""
        lo = np.asarray(lo, dtype=np.float64)
        n_cells = np.maximum(np.ceil((np.asarray(hi) - lo) / resolution).astype(int) + 1, 2)
        cols, rows = int(n_cells[0]), int(n_cells[1])
        if rows * cols > _MAX_GRID_CELLS:
            raise PlanningError(
                f"LiDAR distance grid of {rows}×{cols} cells at {resolution} m is too large; "
                "raise planner.grid_resolution_m or shorten the horizon"
            )
        idx = np.rint((points - lo) / resolution).astype(np.int64)
        keep = (idx[:, 0] >= 0) & (idx[:, 0] < cols) & (idx[:, 1] >= 0) & (idx[:, 1] < rows)
        dist: np.ndarray
        if not keep.any():
            dist = np.full((rows, cols), np.inf, dtype=np.float32)
            return cls(dist, lo, float(resolution))
        cells = idx[keep]
        if len(cells) <= _STAMP_POINTS and max(rows, cols) <= _STAMP_SIDE:  # few points
            return cls(_stamped(cells, rows, cols, resolution, offsets), lo, float(resolution))
        import cv2  # here: a worker builds its model stack without importing OpenCV

        free = np.full((rows, cols), 255, dtype=np.uint8)
        free[cells[:, 1], cells[:, 0]] = 0
        pixels = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)  # float32
        # OpenCV's float32 result is a few ulps off sqrt(integer), and not the same ulps from one
        # call to the next on the same input: square, round to the integer squared cell distance
        # and take its correctly rounded root, so the grid is exact and deterministic (integers
        # stay exact in float32 well past any distance the planner reads, ~600 cells).
        np.multiply(pixels, pixels, out=pixels)
        np.rint(pixels, out=pixels)
        np.sqrt(pixels, out=pixels)
        np.multiply(pixels, np.float32(resolution), out=pixels)
        return cls(pixels, lo, float(resolution))

    @cached_property
    def _rounding(self) -> float:
        """Float32 rounding slack for any finite distance in the grid (at most its diagonal)."""
        rows, cols = self.distance.shape
        return _F32_SLACK * self.resolution * float(np.hypot(rows, cols))

    @property
    def error_bound(self) -> float:
        """Bound on |nearest-cell value − true distance| for any position inside the box."""
        return self.resolution * np.sqrt(2.0) + self._rounding

    def lookup(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest-cell distance at positions inside the box, and its error bound there.

        The true distance to the nearest point differs by at most the query's own snap to
        the cell centre plus half a cell diagonal (the points' snap).
        """
        flat, slack = self.cells(x, y)
        return self.distance.ravel()[flat], slack

    def cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`lookup`'s flat cell indices and error bounds, which depend on the box alone (not on
        the points): positions looked up on several grids of one box can keep them."""
        cols = self.distance.shape[1]
        fx = (x - self.origin[0]) / self.resolution
        fy = (y - self.origin[1]) / self.resolution
        cx, cy = np.rint(fx), np.rint(fy)
        flat = (cy * cols + cx).astype(np.int64)
        ex, ey = fx - cx, fy - cy
        snap = np.sqrt(ex * ex + ey * ey)  # np.hypot is several times slower here
        return flat, self.resolution * (snap + _HALF_DIAG) + self._rounding

    @property
    def box_key(self) -> tuple[bytes, float, tuple[int, ...]]:
        """What `cells` depends on: origin, resolution and shape."""
        return self.origin.tobytes(), self.resolution, self.distance.shape

    def bounds(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds on the true distance from positions (inside the box) to the
        nearest point."""
        d, slack = self.lookup(x, y)
        return d - slack, d + slack


class OffsetTable:
    """The squared-offset table `DistanceGrid.build` stamps few-point grids from, grown on demand
    and kept by its owner (a planner): a read-only memo of a pure function (any table at least
    as large gives the same slices). It is replaced whole, never changed in place, so a thread
    reads either the old table or the new one, both right; no lock is needed."""

    def __init__(self) -> None:
        self._table = np.zeros((1, 1), dtype=np.int32)

    def get(self, rows: int, cols: int) -> np.ndarray:
        """(2·rows − 1, 2·cols − 1) int32 squared cell offsets dr² + dc², centre at
        (rows − 1, cols − 1), or a larger table with the same centre convention's slices."""
        tbl = self._table
        have_r, have_c = (tbl.shape[0] + 1) // 2, (tbl.shape[1] + 1) // 2
        if rows > have_r or cols > have_c:
            tbl = _offset_table(max(rows, have_r), max(cols, have_c))
            self._table = tbl
        return tbl


def _offset_table(rows: int, cols: int) -> np.ndarray:
    """(2·rows − 1, 2·cols − 1) read-only int32 squared cell offsets, centre (rows − 1, cols − 1)."""
    dr = np.arange(-(rows - 1), rows, dtype=np.int32)[:, None]
    dc = np.arange(-(cols - 1), cols, dtype=np.int32)[None, :]
    tbl = dr * dr + dc * dc
    tbl.setflags(write=False)
    return tbl


def _stamped(
    cells: np.ndarray, rows: int, cols: int, resolution: float, offsets: OffsetTable | None
) -> np.ndarray:
    """The exact distance grid of a few occupied (col, row) `cells`: each cell's window of the
    squared-offset table, minimum over cells, then the root as `build` takes it (the same
    float32 values as the rounded transform: both are sqrt(float32(integer)) · resolution)."""
    tbl = _offset_table(rows, cols) if offsets is None else offsets.get(rows, cols)
    cr, cc = (tbl.shape[0] - 1) // 2, (tbl.shape[1] - 1) // 2
    top, left = cr - cells[:, 1], cc - cells[:, 0]
    acc = tbl[top[0] : top[0] + rows, left[0] : left[0] + cols].copy()
    for r0, c0 in zip(top[1:].tolist(), left[1:].tolist(), strict=True):  # a few points
        np.minimum(acc, tbl[r0 : r0 + rows, c0 : c0 + cols], out=acc)
    out = acc.astype(np.float32)
    np.sqrt(out, out=out)
    np.multiply(out, np.float32(resolution), out=out)
    return out


@dataclass(frozen=True)
class Footprint:
    """The robot's rectangle (centred on its origin) with a margin, and the discs that bound it.

    Covering discs (one per cell of a `cells` grid over the rectangle) contain it: no scan point
    within any of them means free. Inscribed discs on the long axis lie inside it: a point in one
    of them is a hit.
    """

    half_length: float  # along robot x, m
    half_width: float  # along robot y, m
    cells: tuple[int, int] = (4, 2)  # covering discs along x and across y

    @classmethod
    def from_robot(cls, robot: RobotConfig, margin: float) -> Footprint:
        """The robot's rectangle grown by `margin` on every side."""
        return cls(0.5 * robot.length + margin, 0.5 * robot.width + margin)

    def covering_discs(self) -> tuple[np.ndarray, float]:
        """(k, 2) body-frame centres and the radius of discs whose union holds the rectangle."""
        return self._covering

    @cached_property
    def _covering(self) -> tuple[np.ndarray, float]:
        nx, ny = self.cells
        hx, hy = self.half_length / nx, self.half_width / ny
        cx = -self.half_length + hx * (2 * np.arange(nx) + 1)
        cy = -self.half_width + hy * (2 * np.arange(ny) + 1)
        centres = np.stack(np.meshgrid(cx, cy, indexing="ij"), axis=-1).reshape(-1, 2)
        return centres, float(np.hypot(hx, hy))

    def inscribed_discs(self) -> tuple[np.ndarray, float]:
        """(k, 2) body-frame centres and the radius of discs that lie inside the rectangle."""
        return self._inscribed

    @cached_property
    def _inscribed(self) -> tuple[np.ndarray, float]:
        r = min(self.half_length, self.half_width)
        span = max(self.half_length, self.half_width) - r
        s = np.array([-span, 0.0, span]) if span > 0 else np.zeros(1)
        z = np.zeros_like(s)
        centres = np.stack([s, z] if self.half_length >= self.half_width else [z, s], axis=-1)
        return centres, r

    @cached_property
    def half_diagonal(self) -> float:
        """Radius of the circle about the origin that holds the rectangle, m."""
        return float(np.hypot(self.half_length, self.half_width))

    @cached_property
    def extent(self) -> float:
        """Largest distance from the robot origin that any bounding disc reaches, m."""
        centres, r = self.covering_discs()
        return max(float(np.max(np.hypot(centres[:, 0], centres[:, 1])) + r), self.half_diagonal)

    def contains(self, local_xy: np.ndarray) -> np.ndarray:
        """(...,) whether (..., 2) points in the robot's own frame lie in the closed rectangle."""
        return (np.abs(local_xy[..., 0]) <= self.half_length) & (
            np.abs(local_xy[..., 1]) <= self.half_width
        )


def _exact_hits(
    x: np.ndarray, y: np.ndarray, c: np.ndarray, s: np.ndarray, points: np.ndarray, fp: Footprint
) -> np.ndarray:
    """(P,) whether any of (M, 2) points lies in the footprint at each pose (x, y, cos, sin).

    Poses are sorted into metre cells and tested in chunks of neighbours, so each chunk only
    meets the points inside its own bounding box widened by the footprint's half-diagonal.
    A point is inside when its body-frame coordinates, lx = c·px + s·py − (c·x + s·y) and
    ly = c·py − s·px − (c·y − s·x), are within the half extents: two small matrix products.
    """
    p = len(x)
    out = np.zeros(p, dtype=bool)
    if len(points) == 0 or p == 0:
        return out
    a, b = fp.half_length, fp.half_width
    dense = p * len(points) <= _DENSE_PAIRS  # few pairs: one block of all, no sorting
    order = None if dense else np.argsort(np.floor(y) * 1e4 + np.floor(x), kind="stable")
    xs, ys, cs, ss = (x, y, c, s) if order is None else (x[order], y[order], c[order], s[order])
    rot_x = np.stack([cs, ss], axis=1)  # (P, 2) rows give lx + (c·x + s·y)
    rot_y = np.stack([-ss, cs], axis=1)
    ax = (cs * xs + ss * ys)[:, None]
    ay = (cs * ys - ss * xs)[:, None]
    ax_lo, ax_hi, ay_lo, ay_hi = ax - a, ax + a, ay - b, ay + b
    if order is None:
        near = points.T
        lx, ly = rot_x @ near, rot_y @ near
        return ((lx >= ax_lo) & (lx <= ax_hi) & (ly >= ay_lo) & (ly <= ay_hi)).any(axis=1)
    starts = np.arange(0, p, _EXACT_CHUNK)
    reach = fp.half_diagonal
    x_lo, x_hi = np.minimum.reduceat(xs, starts) - reach, np.maximum.reduceat(xs, starts) + reach
    y_lo, y_hi = np.minimum.reduceat(ys, starts) - reach, np.maximum.reduceat(ys, starts) + reach
    by_x = points[np.argsort(points[:, 0], kind="stable")]  # a chunk's x range is one slice
    first = np.searchsorted(by_x[:, 0], x_lo, side="left")
    last = np.searchsorted(by_x[:, 0], x_hi, side="right")
    hit = np.zeros(p, dtype=bool)
    for j, i in enumerate(starts):  # chunks of nearby poses, not a per-candidate loop
        band = by_x[first[j] : last[j]]
        near = band[(band[:, 1] >= y_lo[j]) & (band[:, 1] <= y_hi[j])].T  # (2, M')
        if not near.shape[1]:
            continue
        sl = slice(i, i + _EXACT_CHUNK)
        lx, ly = rot_x[sl] @ near, rot_y[sl] @ near  # (P', M')
        inside = (lx >= ax_lo[sl]) & (lx <= ax_hi[sl]) & (ly >= ay_lo[sl]) & (ly <= ay_hi[sl])
        hit[sl] = inside.any(axis=1)
    out[order] = hit
    return out


def first_hits(
    x: np.ndarray,
    y: np.ndarray,
    cos_yaw: np.ndarray,
    sin_yaw: np.ndarray,
    fp: Footprint,
    grid: DistanceGrid,
    points: np.ndarray,
    centre: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) index of the first rollout pose whose footprint holds a scan point (T when none),
    and the (N, T) grid distance at each pose centre (its nearest cell; the clearance term).
    `centre` may pass in `grid.lookup` of the flattened pose centres when already taken.

    Poses are (N, T) arrays. `grid` must be built from `points` over a box holding every pose
    with `fp.extent` plus the grid's error bound to spare, so no point that matters lies outside.
    The pose centre's look-up decides open space and deep contact; the exact test takes the
    rest before each candidate's first certain hit (a second level of bounding-disc look-ups
    before it measured slower on the benchmark scenes than testing those poses exactly).
    """
    n, t = x.shape
    xf, yf, cf, sf = x.ravel(), y.ravel(), cos_yaw.ravel(), sin_yaw.ravel()
    r_in = min(fp.half_length, fp.half_width)
    dist, slack = grid.lookup(xf, yf) if centre is None else centre
    sure_hit = dist + slack < r_in
    sure_free = dist - slack > fp.half_diagonal
    first_sure = first_true(sure_hit.reshape(n, t))  # (N,)
    # Undecided poses need the exact test, but only before the candidate's first certain hit.
    before = (np.arange(t)[None, :] < first_sure[:, None]).ravel()
    need = ~sure_hit & ~sure_free & before
    idx = np.flatnonzero(need)
    if idx.size == 0:
        return first_sure, dist.reshape(n, t)
    hit = sure_hit.copy()
    hit[idx] = _exact_hits(xf[idx], yf[idx], cf[idx], sf[idx], points, fp)
    return first_true(hit.reshape(n, t)), dist.reshape(n, t)


def first_true(mask: np.ndarray) -> np.ndarray:
    """(N,) index of the first True in each row of an (N, T) mask, T where a row has none.

    `argmax` finds the first True (0 for none) and one gather tells the two apart: `any` over
    the short rows (a reduction over the inner axis) cost as much again as both."""
    first = mask.argmax(axis=1)
    out: np.ndarray = np.where(mask[np.arange(len(mask)), first], first, mask.shape[1])
    return out


def grid_box(x: np.ndarray, y: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
    """xy box around every rollout pose (and the start) widened by `pad` on each side."""
    lo = np.array([min(x.min(), 0.0), min(y.min(), 0.0)]) - pad
    hi = np.array([max(x.max(), 0.0), max(y.max(), 0.0)]) + pad
    return lo, hi
