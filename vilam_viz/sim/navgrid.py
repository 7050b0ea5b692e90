"""Navigation functions on a grid: shortest free-space distance to a goal, and the way downhill."""

# Both the expert driver (for the robot, inflated by its half-width) and the pedestrians (inflated
# by a body radius) use one so that static geometry never traps them in a local minimum, which a
# straight pull towards the goal would (a fence ring across the line to the goal, a table group).
# Dijkstra runs on an 8-connected grid with scipy's csgraph.

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from vilam_viz.errors import SimError


@dataclass(frozen=True)
class NavField:
    """Remaining path length to a goal over a grid, with clearance to obstacles and descent direction."""

    x0: float
    y0: float
    cell: float
    dist: np.ndarray  # (H, W) metres to the goal through free space; large where blocked
    clear: np.ndarray  # (H, W) metres to the nearest obstacle or grid boundary
    gx: np.ndarray  # (H, W) unit direction of steepest descent, x
    gy: np.ndarray

    def _coords(self, xy: np.ndarray) -> np.ndarray:
        return np.stack([(xy[..., 1] - self.y0) / self.cell, (xy[..., 0] - self.x0) / self.cell])

    def sample(self, grid: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Bilinear lookup of `grid` (one of this field's arrays) at world points (..., 2)."""
        return self.sample_many((grid,), xy)[0]

    def sample_many(self, grids: tuple[np.ndarray, ...], xy: np.ndarray) -> list[np.ndarray]:
        """`sample` of each of `grids` at the same points, their grid coordinates found once."""
        flat = xy.reshape(-1, 2)
        coords = self._coords(flat)
        return [
            ndimage.map_coordinates(g, coords, order=1, mode="nearest").reshape(xy.shape[:-1])
            for g in grids
        ]

    def direction(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) descent directions at world points (N, 2), nearest cell (cheap, for people)."""
        h, w = self.dist.shape
        j = np.clip(np.round((xy[:, 0] - self.x0) / self.cell).astype(np.int64), 0, w - 1)
        i = np.clip(np.round((xy[:, 1] - self.y0) / self.cell).astype(np.int64), 0, h - 1)
        return np.stack([self.gx[i, j], self.gy[i, j]], axis=-1)


def build_field(
    polygons: list[np.ndarray],
    bounds: tuple[float, float, float, float],
    goal: tuple[float, float],
    cell: float,
    inflate: float,
    soft: float = 0.45,
    soft_weight: float = 2.5,
    name: str = "",
) -> NavField:
    """Rasterise convex footprints, block cells closer than `inflate`, run Dijkstra from `goal`.

    Edge costs grow near obstacles (soft_weight · exp(-gap / soft)) so paths keep a margin.
    The grid boundary counts as an obstacle.
    """
    bx0, bx1, by0, by1 = bounds
    w, h = math.ceil((bx1 - bx0) / cell) + 1, math.ceil((by1 - by0) / cell) + 1
    occ = np.zeros((h, w), np.uint8)
    polys = [
        np.round(((np.asarray(p) - [bx0, by0]) / cell) * 16).astype(np.int32) for p in polygons
    ]
    if polys:
        cv2.fillPoly(occ, polys, 1, cv2.LINE_8, 4)
        cv2.polylines(occ, polys, True, 1, 1, cv2.LINE_8, 4)  # thin things (fences) stay closed
    occ[0, :] = occ[-1, :] = 1
    occ[:, 0] = occ[:, -1] = 1
    clear = ndimage.distance_transform_edt(occ == 0) * cell
    free = clear >= inflate
    cost = 1.0 + soft_weight * np.exp(-np.maximum(clear - inflate, 0.0) / soft)
    gi, gj = round((goal[1] - by0) / cell), round((goal[0] - bx0) / cell)
    if not (0 <= gi < h and 0 <= gj < w):
        raise SimError(f"{name}: goal {tuple(goal)} is outside the grid {bounds}")
    if not free[gi, gj]:
        fi, fj = np.nonzero(free)
        if not len(fi):
            raise SimError(f"{name}: no free space around goal {tuple(goal)}")
        k = int(np.argmin((fi - gi) ** 2 + (fj - gj) ** 2))
        gi, gj = int(fi[k]), int(fj[k])
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    fr, cr = free.ravel(), cost.ravel()
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = idx[: h - di, max(0, -dj) : w - max(0, dj)].ravel()
        b = idx[di:, max(0, dj) : w + min(0, dj) if dj < 0 else w].ravel()
        ok = fr[a] & fr[b]
        length = cell * math.hypot(di, dj)
        rows.append(a[ok])
        cols.append(b[ok])
        vals.append(length * 0.5 * (cr[a[ok]] + cr[b[ok]]))
    r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    graph = coo_matrix((v, (r, c)), shape=(h * w, h * w)).tocsr()
    d = dijkstra(graph, directed=False, indices=int(idx[gi, gj])).reshape(h, w)
    finite = np.isfinite(d)
    worst = float(d[finite].max()) if finite.any() else 0.0
    # blocked cells: beyond any reachable value, rising towards obstacles so the descent points out
    dist = np.where(finite, d, worst + 5.0 + 10.0 * np.maximum(inflate - clear, 0.0))
    sm = cv2.GaussianBlur(dist.astype(np.float32), (5, 5), 1.0)
    gy, gx = np.gradient(sm)
    norm = np.maximum(np.hypot(gx, gy), 1e-9)
    return NavField(
        bx0,
        by0,
        cell,
        dist,
        clear,
        (-gx / norm).astype(np.float32),
        (-gy / norm).astype(np.float32),
    )
