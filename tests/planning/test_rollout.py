"""The grid rollout (the planner's fast path) equals the general per-sample rollout bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vilam_viz.planning.rollout import rollout_grid, rollout_parts, rollout_times
from vilam_viz.planning.window import grid_samples, sample_window, window_axes
from vilam_viz.types import Twist2D

speeds = st.lists(st.floats(-1.0, 2.0, allow_nan=False), min_size=1, max_size=12)
turns = st.lists(st.floats(-2.0, 2.0, allow_nan=False), min_size=1, max_size=22)


@settings(max_examples=60, deadline=None)
@given(speeds, turns, st.integers(1, 40))
def test_grid_equals_parts(v: list[float], w: list[float], steps: int) -> None:
    v_axis, w_axis = np.array(v), np.array([0.0, *w])  # ω = 0 (a straight line) included
    times = rollout_times(3.0, steps)
    xyz, cos_yaw, sin_yaw = rollout_grid(v_axis, w_axis, times)
    x, y, yaw, c, s = rollout_parts(grid_samples(v_axis, w_axis), times)
    for got, want in zip(
        (xyz[0], xyz[1], xyz[2], cos_yaw, sin_yaw), (x, y, yaw, c, s), strict=True
    ):
        assert np.array_equal(got, want)
    xyz2, none_c, none_s = rollout_grid(v_axis, w_axis, times, trig=False)
    assert none_c is None and none_s is None and np.array_equal(xyz2, xyz)


def test_window_axes_build_the_sampled_grid() -> None:
    window = (0.1, 0.7, -0.5, 0.4)
    current = Twist2D(0.4, 0.1)
    v, w = window_axes(window, current, 11, 21)
    np.testing.assert_array_equal(grid_samples(v, w), sample_window(window, current, 11, 21))
    assert 0.4 in v and 0.1 in w and 0.0 in w
