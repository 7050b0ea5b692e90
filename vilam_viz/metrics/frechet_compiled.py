"""The exact discrete Fréchet DP compiled with numba, for long curves (an episode's path against
the expert's): the same squared distances, max and min as `frechet`, so the same bits."""

# Why a second implementation: the anti-diagonal numpy DP (`frechet`) pays a few numpy calls per
# diagonal, which at 1,000-2,000 points left it at 85-101x similaritymeasures on one AMD EPYC host
# (benchmarks/frechet.py) where the issue asks >= 100x on every CPU. The row-by-row loop below
# is what similaritymeasures runs, compiled: no call overhead per cell. Each cell's squared
# distance is summed over coordinates in order from 0.0, as `frechet` does, and the DP only takes
# max and min, so the result is bit-identical. numba is optional (`pip install -e '.[fast]'`):
# without it, or for short curves where the JIT's first-call cost (about a second, cached on disk
# after) is not worth it, `frechet` uses the numpy DP.

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["compiled_kernel"]


@functools.cache
def compiled_kernel() -> Callable[[np.ndarray, np.ndarray], float] | None:
    """The compiled squared-Fréchet function of two (n, d) / (m, d) float64 curves, or None when
    numba is not installed (or fails to import with this numpy)."""
    try:
        from numba import njit
    except Exception:  # ImportError, or numba refusing this numpy version
        return None
    jit: Any = njit(cache=True, nogil=True, fastmath=False)
    return jit(_squared_frechet_rows)


def _squared_frechet_rows(p: np.ndarray, q: np.ndarray) -> float:
    """Squared discrete Fréchet distance, one DP row at a time (plain loops, for numba)."""
    n, d = p.shape
    m = q.shape[0]
    prev = np.empty(m)
    cur = np.empty(m)
    for i in range(n):
        for j in range(m):
            s = 0.0
            for a in range(d):
                t = q[j, a] - p[i, a]
                s += t * t
            if i == 0 and j == 0:
                best = s
            elif i == 0:
                best = max(cur[j - 1], s)
            elif j == 0:
                best = max(prev[0], s)
            else:
                best = max(min(prev[j], prev[j - 1], cur[j - 1]), s)
            cur[j] = best
        prev, cur = cur, prev
    return float(prev[m - 1])
