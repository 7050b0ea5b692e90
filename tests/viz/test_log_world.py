"""Top-down world logging read back: pose, scan, candidates in the robot frame, ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.viz.rrd import rows, verify
from vilam_viz.groundtruth import ObstacleGT, PersonGT
from vilam_viz.viz import (
    CandidateSet,
    PathTrail,
    RrdSink,
    log_candidates_3d,
    log_goal,
    log_obstacles,
    log_people,
    log_polyline_3d,
    log_robot_body,
    log_robot_pose,
    log_scan,
    log_world_axes,
)
from vilam_viz.viz.log_world import thin_candidates


def test_world_entities(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    n, t = 40, 10
    traj = rng.normal(size=(n, t, 3)).astype(np.float32)
    cs = CandidateSet(
        pixels=np.zeros((n, t, 2)),
        valid=np.zeros((n, t), bool),
        cost=rng.random(n),
        admissible=rng.random(n) > 0.3,
        chosen=7,
        trajectories=traj,
    )
    scan = rng.normal(size=(360, 2))
    out = tmp_path / "w.rrd"
    obstacles = [
        ObstacleGT(1, "curb", [(0, 0), (1, 0), (1, 0.2)], 0.1),
        ObstacleGT(2, "box", [(3, 3), (4, 3), (4, 4)], 1.0),
    ]
    trail = PathTrail(min_step=0.5)
    with RrdSink(out) as sink:
        p = sink.paths
        log_world_axes(sink.rec)
        log_robot_body(sink.rec, p.robot_body, 0.99, 0.67)
        log_obstacles(sink.rec, p.obstacles, obstacles)
        for k in range(5):
            sink.set_time(k, k)
            log_robot_pose(sink.rec, p.robot, (k * 0.3, 1.0, np.pi / 2))
            log_scan(sink.rec, p.scan, scan, max_points=180)
            log_candidates_3d(sink.rec, p.world_plan("vilam"), cs, max_candidates=10, max_points=4)
            log_candidates_3d(
                sink.rec, p.world_plan("vanp"), cs, show_all=False, chosen_color=(1, 2, 3)
            )
            log_people(sink.rec, p.people, [PersonGT(1, 2.0, k, 0.5, 0.0, 0.3)] if k < 4 else [])
            trail.add(k * 0.3, 1.0)
            log_polyline_3d(sink.rec, p.world_path("human"), trail.points)
            log_goal(sink.rec, p.goal, (8.0, 1.0))
    assert verify(out).returncode == 0
    pose = rows(out, "/world/robot")
    assert pose["frame"] == list(range(5))
    assert pose["Transform3D:translation"][2] == [[pytest.approx(0.6), 1.0, 0.0]]
    aa = pose["Transform3D:rotation_axis_angle"][0][0]
    assert aa["angle"] == pytest.approx(np.pi / 2) and aa["axis"] == [0.0, 0.0, 1.0]
    pts = np.array(rows(out, "/world/robot/scan")["Points3D:positions"][0])
    assert pts.shape == (180, 3)
    np.testing.assert_allclose(pts[:, :2], scan[::2], atol=1e-6)  # robot frame, as given
    fan = rows(out, "/world/robot/plan/vilam/candidates")["LineStrips3D:strips"][0]
    keep = thin_candidates(n, 10, 7)
    assert len(fan) == len(keep) == 11 and 7 in keep
    np.testing.assert_allclose(np.array(fan[0])[:, :2], traj[0, [0, 3, 6, 9], :2], atol=1e-6)
    chosen = rows(out, "/world/robot/plan/vilam/chosen")["LineStrips3D:strips"][0][0]
    np.testing.assert_allclose(np.array(chosen)[:, :2], traj[7, :, :2], atol=1e-6)
    vanp = rows(out, "/world/robot/plan/vanp/candidates")
    assert vanp["Clear:is_recursive"][0] == [False]  # only the chosen one for this method
    assert rows(out, "/world/robot/plan/vanp/chosen")["LineStrips3D:colors"][0] == [0x010203FF]
    people = rows(out, "/world/people")
    assert people["frame"] == list(range(5)) and people["Points3D:radii"][0] == [pytest.approx(0.3)]
    assert people["Clear:is_recursive"][4] == [True]
    obst = rows(out, "/world/obstacles", static=True)
    assert obst["LineStrips3D:labels"][0] == ["curb", "box"]
    assert len(obst["LineStrips3D:strips"][0][0]) == 4  # closed outline
    path = rows(out, "/world/path/human")
    assert path["Clear:is_recursive"][0] == [False]  # a single point is no path yet
    np.testing.assert_allclose(
        np.array(path["LineStrips3D:strips"][-1][0])[:, 0], [0.0, 0.6, 1.2], atol=1e-6
    )


def test_path_trail_spacing() -> None:
    trail = PathTrail(min_step=1.0)
    for x in np.arange(0, 5.01, 0.25):
        trail.add(x, 0.0)
    pts = trail.points
    assert pts[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    trail.add(5.5, 0.0)
    assert trail.points[-1].tolist() == [5.5, 0.0] and len(trail) == 7
    assert PathTrail().points.shape == (0, 2) and len(PathTrail()) == 0


def test_path_trail_keeps_every_kept_point_over_a_long_drive() -> None:
    """Hundreds of kept points (past its first buffer), each the pose as added, the newest
    last; a returned array is the caller's (a later add does not change it)."""
    rng = np.random.default_rng(3)
    xy = np.cumsum(rng.normal(0.0, 0.04, (3000, 2)), axis=0)
    trail = PathTrail(min_step=0.1)
    kept: list[tuple[float, float]] = []
    for x, y in xy:
        trail.add(x, y)
        head = (float(x), float(y))
        if not kept or np.hypot(x - kept[-1][0], y - kept[-1][1]) >= 0.1:
            kept.append(head)
        pts = trail.points
        expected = kept if kept[-1] == head else [*kept, head]
        assert pts.dtype == np.float64 and pts.tolist() == [list(p) for p in expected]
    assert len(kept) > 300
    before = trail.points.copy()
    held = trail.points
    trail.add(1e3, 1e3)
    assert np.array_equal(held, before)
    held[:] = -1.0  # and writing into it leaves the trail as it was (no view of its buffer)
    assert np.array_equal(trail.points[: len(before) - 1], before[:-1])
    assert trail.points[-1].tolist() == [1e3, 1e3]
