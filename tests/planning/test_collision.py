"""The LiDAR distance grid and the footprint test: grid within its bound, hits exact at any cell size."""

from __future__ import annotations

import numpy as np
import pytest

from vilam_viz.planning.collision import DistanceGrid, Footprint, first_hits, grid_box
from vilam_viz.planning.rollout import rollout_parts, rollout_times
from vilam_viz.robot import RobotConfig


def _brute_first_hits(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, points: np.ndarray, fp: Footprint
) -> np.ndarray:
    n, t = x.shape
    out = np.full(n, t)
    for i in range(n):
        for k in range(t):
            c, s = np.cos(yaw[i, k]), np.sin(yaw[i, k])
            dx, dy = points[:, 0] - x[i, k], points[:, 1] - y[i, k]
            if np.any(
                (np.abs(c * dx + s * dy) <= fp.half_length)
                & (np.abs(c * dy - s * dx) <= fp.half_width)
            ):
                out[i] = k
                break
    return out


def test_grid_distance_within_its_bound() -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform(-2, 2, (300, 2))
    grid = DistanceGrid.build(pts, np.array([-3.0, -3.0]), np.array([3.0, 3.0]), 0.05)
    q = rng.uniform(-2.5, 2.5, (2000, 2))
    true = np.min(np.linalg.norm(q[:, None] - pts[None], axis=-1), axis=1)
    err = np.abs(grid.lookup(q[:, 0], q[:, 1])[0] - true)
    assert err.max() <= grid.error_bound
    assert err.max() > 0.2 * grid.error_bound  # the bound is not vacuously loose
    lo, hi = grid.bounds(q[:, 0], q[:, 1])
    assert np.all(lo <= true) and np.all(true <= hi)
    assert np.all(hi - lo <= 2 * grid.error_bound)


def test_empty_grid_is_infinitely_far() -> None:
    grid = DistanceGrid.build(np.zeros((0, 2)), np.array([0.0, 0.0]), np.array([1.0, 1.0]), 0.1)
    lo, hi = grid.bounds(np.array([0.5]), np.array([0.5]))
    assert np.isinf(lo).all() and np.isinf(hi).all()


def test_discs_bound_the_rectangle() -> None:
    fp = Footprint.from_robot(RobotConfig(), 0.05)
    rng = np.random.default_rng(2)
    p = rng.uniform(-1, 1, (20000, 2))
    in_rect = fp.contains(p)
    centres, r_cov = fp.covering_discs()
    d = np.linalg.norm(p[:, None] - centres[None], axis=-1)  # (M, k)
    assert np.all((d <= r_cov).any(axis=1)[in_rect])  # covering discs hold the rectangle
    assert np.all(np.hypot(p[:, 0], p[:, 1])[in_rect] <= fp.half_diagonal)
    assert np.all(np.hypot(p[:, 0], p[:, 1])[(d <= r_cov).any(axis=1)] <= fp.extent)
    inner, r_in = fp.inscribed_discs()
    in_inner = (np.linalg.norm(p[:, None] - inner[None], axis=-1) <= r_in).any(axis=1)
    assert in_inner.sum() > 1000 and np.all(in_rect[in_inner])  # inscribed discs lie inside


@pytest.mark.parametrize("resolution", [0.01, 0.05, 0.2, 0.5])
def test_first_hits_are_exact_at_any_grid_resolution(resolution: float) -> None:
    """Coarse grids send most poses to the exact test, fine ones decide most by the grid:
    either way the answer is the brute-force rectangle test's."""
    rng = np.random.default_rng(3)
    v = np.linspace(-0.5, 1.0, 7)
    w = np.linspace(-2.0, 2.0, 9)
    samples = np.stack(np.meshgrid(v, w, indexing="ij"), -1).reshape(-1, 2)
    x, y, yaw, c, s = rollout_parts(samples, rollout_times(3.0, 20))
    r = rng.uniform(0.8, 3.0, 60)
    a = rng.uniform(-np.pi, np.pi, 60)
    pts = np.stack([r * np.cos(a), r * np.sin(a)], 1)
    fp = Footprint.from_robot(RobotConfig(), 0.05)
    lo, hi = grid_box(x, y, fp.extent + 3 * resolution)
    grid = DistanceGrid.build(pts, lo, hi, resolution)
    got, _ = first_hits(x, y, c, s, fp, grid, pts)
    want = _brute_first_hits(x, y, yaw, pts, fp)
    np.testing.assert_array_equal(got, want)
    assert (want == 0).sum() < 10 and (want > 0).sum() - (want == 20).sum() > 10  # hits on the way
    assert (want == 20).sum() > 3  # and misses
