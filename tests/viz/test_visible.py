"""Candidates visible at every speed (issue 13): a slow rollout that ends before the first ground
the camera sees is continued on its own arc, for display, until the camera sees it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.viz.visible import extend_to_visible, first_visible_ground

CAM = CameraModel.from_config(CameraConfig())  # the D435i on the Husky: ground visible from ~1.4 m


def _arcs(vs: list[float], w: float, horizon: float = 3.0, dt: float = 0.1) -> np.ndarray:
    """Constant (v, ω) unicycle rollouts from the origin, (N, T, 3), exact integration."""
    t = np.arange(1, round(horizon / dt) + 1) * dt
    out = []
    for v in vs:
        yaw = w * t
        if abs(w) < 1e-12:
            x, y = v * t, np.zeros_like(t)
        else:
            x, y = v / w * np.sin(yaw), v / w * (1 - np.cos(yaw))
        out.append(np.stack([x, y, yaw], -1))
    return np.array(out)


def test_slow_rollouts_become_visible_fast_ones_unchanged() -> None:
    x0 = first_visible_ground(CAM)
    assert 1.2 < x0 < 1.6
    traj = _arcs([0.2, 0.3, 1.0], 0.05)  # 0.6 m and 0.9 m end unseen; 3 m is seen
    plain_uv, plain_ok = CAM.project_ground(traj[..., :2])
    assert not plain_ok[0].any() and not plain_ok[1].any() and plain_ok[2].any()
    d = extend_to_visible(traj, CAM)
    assert d.extended == 2
    for i in (0, 1):  # now drawn: visible points, all of them on the continuation
        assert d.valid[i].any() and not (d.valid[i] & d.planned[i]).any()
    # the fast one is not continued: the planner's own points, projected as before
    assert np.array_equal(d.valid[2, :30], plain_ok[2]) and not d.valid[2, 30:].any()
    np.testing.assert_allclose(d.pixels[2, :30][plain_ok[2]], plain_uv[2][plain_ok[2]])


def test_continuation_stays_on_the_arc() -> None:
    v, w, dt = 0.25, 0.3, 0.1
    traj = _arcs([v], w, horizon=3.0, dt=dt)
    d = extend_to_visible(traj, CAM)
    longer = _arcs([v], w, horizon=3.0 + dt * (d.pixels.shape[1] - 30), dt=dt)
    uv, ok = CAM.project_ground(longer[..., :2])
    m = d.valid[0]
    np.testing.assert_allclose(d.pixels[0][m], uv[0][m], atol=1e-6)  # the same arc, longer
    assert ok[0][m].all()


def test_a_tight_turn_is_continued_but_stays_out_of_view() -> None:
    """Radius 1 m never reaches ground 1.4 m ahead: continuing its arc draws nothing, truthfully."""
    d = extend_to_visible(_arcs([0.2], 0.2), CAM)
    assert d.extended == 1 and not d.valid.any()


def test_turning_on_the_spot_and_stopping_are_not_continued() -> None:
    spin = _arcs([0.0], 1.0)
    spin[..., :2] = 0.0  # turning in place: no forward progress
    d = extend_to_visible(spin, CAM)
    assert d.extended == 0 and d.pixels.shape[1] == 30


@pytest.mark.parametrize("pitch", [0.0, 0.3])
def test_reach_is_measured_from_the_first_visible_ground(pitch: float) -> None:
    cam = CameraModel.from_config(CameraConfig(pitch=pitch))
    d = extend_to_visible(_arcs([0.1], 0.0), cam, reach_m=0.5)
    x_end = first_visible_ground(cam) + 0.5
    last = np.flatnonzero(d.valid[0]).max()
    # the last drawn point lies at about x_end ahead (within one step)
    xy, _ = cam.pixels_to_ground(d.pixels[0, last][None])
    assert xy[0, 0] == pytest.approx(x_end, abs=0.011)


def test_candidate_sets_drawn_from_the_continued_rollouts() -> None:
    from vilam_viz.viz.contents import CandidateSet
    from vilam_viz.viz.visible import visible_candidates

    traj = _arcs([0.2, 0.3], 0.05)
    uv, ok = CAM.project_ground(traj[..., :2])
    cs = CandidateSet(uv, ok, np.array([1.0, 2.0]), np.array([True, True]), 1, traj)
    shown = visible_candidates(cs, CAM)
    assert shown is not None and shown.valid.any() and not cs.valid.any()
    assert shown.chosen == 1 and np.array_equal(shown.cost, cs.cost)
    assert visible_candidates(cs, CAM, reach_m=None) is cs and visible_candidates(cs, None) is cs


def test_drawn_points_project_only_what_is_drawn_and_draw_the_same(tmp_path: Path) -> None:
    """`drawn_points` (the sink's): the same strips as projecting every continued pose."""
    from tests.viz.rrd import rows
    from vilam_viz.viz.contents import CandidateSet
    from vilam_viz.viz.log_camera import decimate_indices, log_candidates_2d
    from vilam_viz.viz.sink import RrdSink
    from vilam_viz.viz.visible import visible_candidates

    traj = np.concatenate([_arcs([0.2, 0.3, 0.5, 1.0], 0.05), _arcs([0.4, 0.6], -0.3)])
    uv, ok = CAM.project_ground(traj[..., :2])
    cost, adm = np.arange(6.0), np.array([True, True, False, True, True, True])
    cs = CandidateSet(uv, ok, cost, adm, 1, traj)
    full = visible_candidates(cs, CAM)
    part = visible_candidates(cs, CAM, drawn_points=20)
    assert full is not None and part is not None and full.pixels.shape == part.pixels.shape
    idx = decimate_indices(full.pixels.shape[1], 20)
    assert full.pixels.shape[1] > 20 and part.valid.sum() < full.valid.sum()  # fewer projected
    np.testing.assert_array_equal(part.valid[:, idx], full.valid[:, idx])
    np.testing.assert_array_equal(part.pixels[:, idx], full.pixels[:, idx])
    np.testing.assert_array_equal(part.pixels[1], full.pixels[1])  # the chosen one: every pose
    np.testing.assert_array_equal(part.valid[1], full.valid[1])
    outs = []
    for name, shown in (("full", full), ("part", part)):
        out = tmp_path / f"{name}.rrd"
        with RrdSink(out) as sink:
            sink.set_time(0, 0)
            log_candidates_2d(sink.rec, "/camera/plan/m", shown, max_points=20)
        outs.append(out)
    drawn = {}
    for leaf in ("candidates", "inadmissible", "chosen"):
        a, b = (rows(o, f"/camera/plan/m/{leaf}")["LineStrips2D:strips"] for o in outs)
        assert a == b
        drawn[leaf] = len(a[0])
    assert drawn["candidates"] >= 3 and drawn["chosen"] == 1, drawn
