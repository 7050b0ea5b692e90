"""Exact discrete Fréchet distance (Eiter & Mannila 1994), vectorised along anti-diagonals.

`similaritymeasures.frechet_dist` computes the same dynamic programme with an O(n·m) pure-Python
double loop (about 1 s for two 1000-point curves on this machine class). Every cell of one
anti-diagonal i + j = k depends only on the two previous anti-diagonals, so a whole diagonal is a
handful of numpy operations: n + m - 1 vectorised steps instead of n·m Python steps, same result
(only max/min of the same Euclidean distances, so it agrees to floating-point rounding of the
distances). A batch axis lets one call score many curves against one reference (every candidate
rollout against the human's path).
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import as_strided

__all__ = ["discrete_frechet", "discrete_frechet_batch"]


def _as_curves(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.ndim != 3:
        raise ValueError(f"curves must be (B, n, d); got shape {p.shape}")
    if q.ndim == 2:
        q = np.broadcast_to(q, (p.shape[0], *q.shape))
    if q.ndim != 3 or q.shape[0] != p.shape[0] or q.shape[2] != p.shape[2]:
        raise ValueError(f"reference must be (m, d) or (B, m, d) matching {p.shape}; got {q.shape}")
    if p.shape[1] == 0 or q.shape[1] == 0:
        raise ValueError("the Fréchet distance needs at least one point on each curve")
    return p, q


# Below this many cells (B·(n+m-1)·n) all distances are computed up front, laid out so that
# each anti-diagonal is contiguous; the loop then does three ufunc calls per diagonal. Larger
# inputs compute each diagonal's distances inside the loop (flat memory, better cache use).
SKEWED_LIMIT = 1 << 20


def _skewed_distances(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(B, n+m-1, n) with [b, k, i] = |p[b, i] - q[b, k - i]| (+inf where k - i is out of range)."""
    b, n, dim = p.shape
    m = q.shape[1]
    sq = np.zeros((b, n, m))
    for a in range(dim):
        sq += (p[:, :, None, a] - q[:, None, :, a]) ** 2
    skewed = np.full((b, n + m - 1, n), np.inf)
    it = skewed.itemsize
    # view[b, i, j] is skewed[b, i + j, i]: element offset (i + j)·n + i = i·(n + 1) + j·n
    view = as_strided(skewed, shape=(b, n, m), strides=(skewed.strides[0], (n + 1) * it, n * it))
    view[...] = np.sqrt(sq)
    return skewed


def discrete_frechet_batch(curves: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Discrete Fréchet distance (Euclidean) of each curve in `curves` (B, n, d) to `reference`.

    `reference` is (m, d), shared by all curves, or (B, m, d), one per curve. Returns (B,) float64.
    """
    p, q = _as_curves(curves, reference)
    b, n, _ = p.shape
    m = q.shape[1]
    skewed = _skewed_distances(p, q) if b * (n + m - 1) * n <= SKEWED_LIMIT else None
    q_rev = q[:, ::-1]  # cell (i, k - i) is (i, m - 1 - k + i) here: contiguous, ascending in i
    # Diagonal k is stored in a length-(n + 2) row, row[i + 1] = ca[i, k - i]. Entries just
    # outside the diagonal's range are +inf, so out-of-range neighbours never win the min;
    # row[0] stays +inf for good.
    prev2 = np.full((b, n + 2), np.inf)
    prev1 = np.full((b, n + 2), np.inf)
    prev1[:, 1] = np.sqrt(np.sum((p[:, 0] - q[:, 0]) ** 2, axis=-1))
    best = np.empty((b, n))
    for k in range(1, n + m - 1):
        lo = max(0, k - (m - 1))
        hi = min(k, n - 1)
        if skewed is not None:
            dist = skewed[:, k, lo : hi + 1]
        else:
            d = p[:, lo : hi + 1] - q_rev[:, m - 1 - k + lo : m - k + hi]
            dist = np.sqrt(np.einsum("bid,bid->bi", d, d))
        out = best[:, : hi + 1 - lo]
        # neighbours of (i, j): (i-1, j) and (i, j-1) on diagonal k-1, (i-1, j-1) on k-2
        np.minimum(prev1[:, lo : hi + 1], prev1[:, lo + 1 : hi + 2], out=out)
        np.minimum(out, prev2[:, lo : hi + 1], out=out)
        cur = prev2  # recycle the oldest row; only the cells next to the new range need resetting
        np.maximum(out, dist, out=cur[:, lo + 1 : hi + 2])
        cur[:, lo] = np.inf
        cur[:, hi + 2] = np.inf
        prev2, prev1 = prev1, cur
    return prev1[:, n].copy()


def discrete_frechet(p: np.ndarray, q: np.ndarray) -> float:
    """Discrete Fréchet distance between two curves `p` (n, d) and `q` (m, d), Euclidean metric."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.ndim != 2 or q.ndim != 2:
        raise ValueError(f"curves must be (n, d) arrays; got shapes {p.shape} and {q.shape}")
    return float(discrete_frechet_batch(p[None], q[None])[0])
