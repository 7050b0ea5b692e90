"""Exact discrete Fréchet distance (Eiter & Mannila 1994), vectorised along anti-diagonals."""

# `similaritymeasures.frechet_dist` runs the same dynamic programme as an O(n·m) pure-Python double
# loop (1.4-3 s for two 1,000-point curves on this machine class). Every cell of an anti-diagonal i
# + j = k depends only on the two previous anti-diagonals, so one diagonal is three numpy calls, and
# the Python loop runs once per diagonal, not once per cell. What keeps those calls few and cheap:
#
# - meet in the middle: the DP runs forward from (0, 0) and, on the reversed curves, backward from
#   (n-1, m-1), each over half of the n + m - 1 diagonals, both in the same numpy calls; the answer
#   is the best crossing of the middle (every monotone path crosses it at one of a few cell pairs);
# - all problems (forward, backward, every curve of a batch) share one 1-D row per diagonal,
#   separated by a row of infinite distance, so the batch costs no extra calls;
# - the DP runs on squared distances and takes one square root at the end. Only max and min touch
#   the values and `sqrt` is monotone, so the result is bit-identical to the DP on distances, and to
#   `similaritymeasures` (whose `cdist` squares and sums coordinate differences in the same order);
# - cell (i, j) lives at flat position c + i - j, split by parity into two arrays: a diagonal fills
#   one contiguous slice, its neighbours (i-1, j) and (i, j-1) lie in the other array, (i-1, j-1) is
#   the old value in the slot being written, and slots never written hold +inf ("outside");
# - distances are computed for blocks of diagonals at once (sliding windows over the reversed,
#   inf-padded reference), few numpy calls on a block that stays in cache.
#
# Plain numpy needs no compiler or LLVM wheel at install and no JIT warm-up on a CLI's first
# call, and its batch axis scores many curves against one reference in one call (every candidate
# rollout against the human's path). For two long curves (at least COMPILED_MIN_CELLS cells) and
# when numba is installed, `discrete_frechet` runs the same DP compiled (`frechet_compiled`): the
# numpy DP measured 85x similaritymeasures at 1,000 points on one AMD EPYC host, under the 100x
# goal (benchmarks/frechet.py). Both give the same bits.

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from vilam_viz.metrics.frechet_compiled import compiled_kernel

__all__ = ["discrete_frechet", "discrete_frechet_batch", "warm_compiled"]

# Distances are computed for about this many cells (problems × diagonals × points) at a time.
CHUNK_CELLS = 1 << 16
# Two curves with at least this many DP cells (n × m) use the compiled DP when numba is installed.
COMPILED_MIN_CELLS = 100_000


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


def _last_two_diagonals(p: np.ndarray, q: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Squared DP of each p[b] (J, n, d) against q[b] (J, m, d), n <= m, over diagonals < steps.

    Returns the values on diagonals steps-1 and steps-2, (J, n) each (index i), +inf outside.
    """
    n_prob, n, dim = p.shape
    m = q.shape[1]
    n_diag = n + m - 1
    # Problem b's cell i is virtual row I = b·(n + 1) + i of one long row; virtual row n of each
    # problem has infinite distance (its values stay +inf), so no problem's neighbours reach into
    # the next problem's cells.
    width = n + 1
    row_len = n_prob * width
    wins, pcs = [], []
    for a in range(dim):
        col = np.full((n_prob, 2 * n - 2 + m), np.inf)
        col[:, n - 1 : n - 1 + m] = q[:, ::-1, a]
        # wins[a][n_diag - 1 - k, b, i] = q[b, k - i, a] (+inf where k - i is out of range)
        wins.append(sliding_window_view(col, n, axis=1).transpose(1, 0, 2))
        pcs.append(np.ascontiguousarray(p[:, :, a]))  # (J, n)
    # virtual cell (I, j) at flat position base + I - j: diagonal k starts at base - k
    base = steps + 1
    half = (base + 2 * row_len + 4) // 2
    store = (np.full(half, np.inf), np.full(half, np.inf))  # positions by parity
    chunk = max(1, min(steps, CHUNK_CELLS // row_len))
    block = np.full((chunk, n_prob, width), np.inf)  # [k - k0, b, i] = |p_i - q_(k-i)|²
    scratch = np.empty((chunk, n_prob, n))
    flat = block.reshape(chunk, row_len)
    for k0 in range(0, steps, chunk):
        k1 = min(steps, k0 + chunk)
        clo = max(0, k0 - (m - 1))  # the columns (i) any diagonal of this block uses
        chi = min(k1 - 1, n - 1) + 1
        blk = block[: k1 - k0]
        blk[..., :clo] = np.inf
        blk[..., chi:] = np.inf
        sq = blk[..., clo:chi]
        rev = slice(n_diag - k1, n_diag - k0)
        np.subtract(wins[0][rev, :, clo:chi][::-1], pcs[0][:, clo:chi], out=sq)
        np.multiply(sq, sq, out=sq)
        if dim > 1:
            tmp = scratch[: k1 - k0, :, clo:chi]
            for a in range(1, dim):
                np.subtract(wins[a][rev, :, clo:chi][::-1], pcs[a][:, clo:chi], out=tmp)
                np.multiply(tmp, tmp, out=tmp)
                np.add(sq, tmp, out=sq)
        s = base - k0
        for t in range(k1 - k0):
            a = s >> 1
            e = (s - 1) >> 1  # (i-1, j) sits at position - 1, (i, j-1) at position + 1
            cur = store[s & 1][a : a + row_len]
            nbr = store[1 - (s & 1)]
            np.minimum(cur, nbr[e : e + row_len], out=cur)  # cur held (i-1, j-1)
            np.minimum(cur, nbr[e + 1 : e + 1 + row_len], out=cur)
            np.maximum(cur, flat[t], out=cur)
            if s == base:  # diagonal 0: each problem starts at its own first distance
                cur[::width] = flat[0, ::width]
            s -= 1
    s = base - (steps - 1)
    last = store[s & 1][s >> 1 : (s >> 1) + row_len].reshape(n_prob, width)[:, :n]
    s += 1
    prev = store[s & 1][s >> 1 : (s >> 1) + row_len].reshape(n_prob, width)[:, :n]
    return last, prev


def _squared_frechet(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Squared discrete Fréchet distance of p (B, n, d) to q (B, m, d) with n <= m; returns (B,)."""
    b, n, _ = p.shape
    n_diag = n + q.shape[1] - 1
    steps = (n_diag + 1) // 2
    # forward problems, then the same on reversed curves (value from a cell to the end)
    last, prev = _last_two_diagonals(
        np.concatenate([p, p[:, ::-1]]), np.concatenate([q, q[:, ::-1]]), steps
    )
    # with c = steps - 1, forward holds diagonals c and c - 1; reversed cell i is forward n-1-i
    f1, f0 = last[:b], prev[:b]
    r1, r0 = last[b:, ::-1], prev[b:, ::-1]  # backward values on diagonals n_diag-1-c, n_diag-c

    def next_i(x: np.ndarray) -> np.ndarray:  # x[:, i + 1], +inf past the end
        return np.concatenate([x[:, 1:], np.full((b, 1), np.inf)], axis=1)

    if n_diag == 2 * steps - 1:
        # both hold diagonal c: a path visits it at some cell, or jumps over it from c-1 to c+1
        visit = np.maximum(f1, r1).min(axis=1)
        jump = np.maximum(f0, next_i(r0)).min(axis=1)
    else:
        # backward holds c + 1 and c + 2: a path leaves diagonal c by (1, 0), (0, 1) or (1, 1),
        # or jumps from c - 1 to c + 1
        after = np.minimum(np.minimum(next_i(r1), r1), next_i(r0))
        visit = np.maximum(f1, after).min(axis=1)
        jump = np.maximum(f0, next_i(r1)).min(axis=1)
    return np.minimum(visit, jump)


def discrete_frechet_batch(
    curves: np.ndarray, reference: np.ndarray, compiled: bool = False
) -> np.ndarray:
    """Discrete Fréchet distance (Euclidean) of each curve in `curves` (B, n, d) to `reference`.

    `reference` is (m, d), shared by all curves, or (B, m, d), one per curve. Returns (B,) float64.
    `compiled`: each curve through numba's DP where numba is installed (the same bits; for a
    caller that pays its import and first call once, as a long replay scoring a few short
    rollouts a frame, where the numpy DP's calls per diagonal dominate)."""
    p, q = _as_curves(curves, reference)
    if p.shape[1] > q.shape[1]:  # the DP is symmetric; the shorter curve spans the diagonals
        p, q = q, p
    kernel = compiled_kernel() if compiled else None
    if kernel is not None:
        return np.sqrt(
            np.array(
                [
                    kernel(np.ascontiguousarray(a), np.ascontiguousarray(b))
                    for a, b in zip(p, q, strict=True)
                ],
                dtype=np.float64,
            )
        )
    return np.sqrt(_squared_frechet(p, q))


def warm_compiled() -> bool:
    """Import numba and load (or compile) its DP now, while the caller waits anyway (a long
    replay waiting for its models): whether the compiled DP is available."""
    kernel = compiled_kernel()
    if kernel is None:
        return False
    kernel(np.zeros((1, 2)), np.zeros((1, 2)))
    return True


def discrete_frechet(p: np.ndarray, q: np.ndarray) -> float:
    """Discrete Fréchet distance between two curves `p` (n, d) and `q` (m, d), Euclidean metric."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.ndim != 2 or q.ndim != 2:
        raise ValueError(f"curves must be (n, d) arrays; got shapes {p.shape} and {q.shape}")
    pb, qb = _as_curves(p[None], q[None])
    if pb.shape[1] > qb.shape[1]:
        pb, qb = qb, pb
    kernel = compiled_kernel() if pb.shape[1] * qb.shape[1] >= COMPILED_MIN_CELLS else None
    if kernel is not None:
        return math.sqrt(kernel(np.ascontiguousarray(pb[0]), np.ascontiguousarray(qb[0])))
    return math.sqrt(float(_squared_frechet(pb, qb)[0]))
