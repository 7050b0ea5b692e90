"""The dynamic window: velocities allowed by the limits (V_s) and reachable in one control period."""

from __future__ import annotations

import math

import numpy as np

from vilam_viz.robot import RobotConfig
from vilam_viz.types import Twist2D


def _reachable(x0: float, lo: float, hi: float, step: float) -> tuple[float, float]:
    """[x0 - step, x0 + step] ∩ [lo, hi]; when they miss (x0 beyond a limit), the nearest limit."""
    a, b = max(lo, x0 - step), min(hi, x0 + step)
    if a > b:  # already outside the limits by more than one period's reach
        a = b = hi if x0 > hi else lo
    return a, b


def dynamic_window(
    current: Twist2D, robot: RobotConfig, period_s: float
) -> tuple[float, float, float, float]:
    """(v_lo, v_hi, w_lo, w_hi): V_s ∩ what the accelerations reach from `current` in `period_s`."""
    v_lo, v_hi = _reachable(float(current.v), robot.v_min, robot.v_max, robot.a_max * period_s)
    w_lo, w_hi = _reachable(float(current.w), -robot.w_max, robot.w_max, robot.alpha_max * period_s)
    return v_lo, v_hi, w_lo, w_hi


def axis_samples(lo: float, hi: float, n: int, special: tuple[float, ...]) -> np.ndarray:
    """`n` evenly spaced values in [lo, hi], with each special value inside it snapped in exactly.

    Specials (in priority order) each replace the nearest not-yet-snapped grid value, so the
    count stays `n` (fixed array shapes for the replay) and e.g. v = 0 is exactly sampled.
    Plain Python: for a few dozen values it is several times faster than numpy calls.
    """
    step = (hi - lo) / (n - 1) if n > 1 else 0.0
    grid = [lo + i * step for i in range(n - 1)] + [hi] if n > 1 else [0.5 * (lo + hi)]
    taken: list[int] = []
    for s in special:
        if not lo <= s <= hi or any(grid[i] == s for i in taken):
            continue
        if len(taken) == n:
            break
        best, gap = -1, math.inf
        for j, g in enumerate(grid):  # the first nearest not yet snapped
            d = abs(g - s)
            if d < gap and j not in taken:
                best, gap = j, d
        grid[best] = s
        taken.append(best)
    grid.sort()
    return np.array(grid)


def window_axes(
    window: tuple[float, float, float, float], current: Twist2D, n_v: int, n_w: int
) -> tuple[np.ndarray, np.ndarray]:
    """The (n_v,) speeds and (n_w,) turn rates of the candidate grid (see `sample_window`)."""
    v_lo, v_hi, w_lo, w_hi = window
    v = axis_samples(v_lo, v_hi, n_v, (0.0, float(current.v)))
    w = axis_samples(w_lo, w_hi, n_w, (0.0, float(current.w)))
    return v, w


def grid_samples(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(len(v)·len(w), 2) v-major grid: all ω for the first v, then the next v."""
    out = np.empty((len(v), len(w), 2))
    out[:, :, 0] = v[:, None]
    out[:, :, 1] = w[None, :]
    return out.reshape(-1, 2)


def sample_window(
    window: tuple[float, float, float, float], current: Twist2D, n_v: int, n_w: int
) -> np.ndarray:
    """(n_v·n_w, 2) candidate (v, ω): v-major grid including 0 and the current value per axis."""
    v, w = window_axes(window, current, n_v, n_w)
    out = np.empty((n_v * n_w, 2))
    out[:, 0] = np.repeat(v, n_w)  # v-major: all ω for the first v, then the next v
    out[:, 1] = np.tile(w, n_v)
    return out
