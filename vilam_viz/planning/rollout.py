"""Exact unicycle arcs for every (v, ω) sample at once, in the robot frame at the planning instant."""

from __future__ import annotations

import numpy as np


def rollout_times(horizon_s: float, steps: int) -> np.ndarray:
    """(T,) times of the rollout poses: t_k = k·horizon/steps, k = 1..steps (the start excluded)."""
    return horizon_s * np.arange(1, steps + 1, dtype=np.float64) / steps


def rollout_xy(samples: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (N, T) x, y of `rollout_parts` alone (same operations, bit for bit)."""
    v = samples[:, 0:1]
    w_unique, which = np.unique(samples[:, 1], return_inverse=True)
    half_u = 0.5 * w_unique[:, None] * times[None, :]  # (W, T)
    sh_u, ch_u = np.sin(half_u), np.cos(half_u)
    q_u = np.divide(sh_u, half_u, out=np.ones_like(half_u), where=half_u != 0.0)  # sin(h)/h
    chord = (v * times[None, :]) * q_u[which]
    return chord * ch_u[which], chord * sh_u[which]


def rollout_parts(
    samples: np.ndarray, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(N, 2) constant (v, ω) and (T,) times to (N, T) x, y, yaw, cos(yaw), sin(yaw).

    Closed form of ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω from the origin: the chord to the pose at
    time t has length v·t·sin(a/2)/(a/2) and direction a/2, with a = ωt the heading. Written so,
    ω → 0 (a straight line) is exact rather than a special case with its own formula, and the
    heading's cosine and sine follow from the half angle without more trigonometry.
    """
    v = samples[:, 0:1]  # (N, 1)
    # The heading ωt depends on ω alone, and a (v, ω) grid holds few distinct ω: take the
    # trigonometry once per distinct ω and spread it over the candidates.
    w_unique, which = np.unique(samples[:, 1], return_inverse=True)
    half_u = 0.5 * w_unique[:, None] * times[None, :]  # (W, T)
    sh_u, ch_u = np.sin(half_u), np.cos(half_u)
    q_u = np.divide(sh_u, half_u, out=np.ones_like(half_u), where=half_u != 0.0)  # sin(h)/h
    sh, ch, q = sh_u[which], ch_u[which], q_u[which]  # (N, T)
    a = 2.0 * half_u[which]
    chord = (v * times[None, :]) * q
    x, y = chord * ch, chord * sh
    cos_a = 1.0 - 2.0 * sh * sh
    sin_a = 2.0 * sh * ch
    return x, y, a, cos_a, sin_a


def rollout_grid(
    v_axis: np.ndarray, w_axis: np.ndarray, times: np.ndarray, trig: bool = True
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """`rollout_parts` for the v-major grid of (V,) speeds × (W,) turn rates, N = V·W.

    Returns (3, N, T) x, y, yaw in one block (the planner's trajectories are a view of it) and
    (N, T) cos(yaw), sin(yaw) (None unless `trig`: only the LiDAR tests need them). Same values
    as `rollout_parts` on the grid's samples, bit for bit (same operations in the same order);
    the ω-only factors are broadcast instead of gathered.
    """
    n_v, n_w, n_t = len(v_axis), len(w_axis), len(times)
    half = 0.5 * np.asarray(w_axis, dtype=np.float64)[:, None] * times[None, :]  # (W, T)
    sh, ch = np.sin(half), np.cos(half)
    q = np.divide(sh, half, out=np.ones_like(half), where=half != 0.0)  # sin(h)/h
    xyz = np.empty((3, n_v, n_w, n_t))
    # Spread each factor to (V, W, T) by assignment, then multiply flat: a broadcasting multiply
    # over the short T axis costs about four times as much (the same products, bit for bit).
    chord = np.empty((n_v, n_w, n_t))
    chord[...] = np.multiply.outer(np.asarray(v_axis, dtype=np.float64), times)[:, None, :]
    factor = np.empty((n_v, n_w, n_t))
    factor[...] = q
    chord *= factor  # (V, W, T)
    factor[...] = ch
    np.multiply(chord, factor, out=xyz[0])
    factor[...] = sh
    np.multiply(chord, factor, out=xyz[1])
    xyz[2] = 2.0 * half
    n = n_v * n_w
    if not trig:
        return xyz.reshape(3, n, n_t), None, None
    cos_yaw, sin_yaw = _spread_trig(sh, ch, n_v)
    return xyz.reshape(3, n, n_t), cos_yaw, sin_yaw


def rollout_trig(
    v_axis: np.ndarray, w_axis: np.ndarray, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The (N, T) cos(yaw), sin(yaw) of `rollout_grid(v_axis, w_axis, times)`, alone."""
    half = 0.5 * np.asarray(w_axis, dtype=np.float64)[:, None] * times[None, :]  # (W, T)
    return _spread_trig(np.sin(half), np.cos(half), len(v_axis))


def _spread_trig(sh: np.ndarray, ch: np.ndarray, n_v: int) -> tuple[np.ndarray, np.ndarray]:
    n_w, n_t = sh.shape
    cs = np.empty((2, n_v, n_w, n_t))
    cs[0] = 1.0 - 2.0 * sh * sh
    cs[1] = 2.0 * sh * ch
    n = n_v * n_w
    return cs[0].reshape(n, n_t), cs[1].reshape(n, n_t)


def rollout(samples: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(N, 2) constant (v, ω) and (T,) times to (N, T, 3) poses (x, y, yaw) from the origin."""
    x, y, a, _, _ = rollout_parts(samples, times)
    return np.stack([x, y, a], axis=-1)
