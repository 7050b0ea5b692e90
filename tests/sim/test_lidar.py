"""The 2D LiDAR scans a plane 0.35 m up: it sees a fence and a person, and never a 0.12 m curb."""

from __future__ import annotations

import math

import numpy as np

from vilam_viz.sim.env import SimEnv
from vilam_viz.sim.lidar import beam_index, cast_rays


def _ahead(env: SimEnv) -> float:
    scan = env.observation().scan
    assert scan is not None
    return float(scan.ranges[beam_index(env.cfg.lidar, 0.0)])


def test_sees_a_fence(make_world) -> None:
    env = SimEnv(
        make_world([{"kind": "fence", "x": 3.0, "y": 0.0, "yaw": math.pi / 2, "length": 4.0}]),
        render=False,
    )
    r = _ahead(env)
    assert 2.9 < r < 3.0  # the rail / post face, 2-4 cm in front of the fence line


def test_sees_a_person(make_world) -> None:
    env = SimEnv(
        make_world(people=[{"state": "standing", "path": [{"x": 3.0, "y": 0.0}]}]), render=False
    )
    r = _ahead(env)
    assert 2.75 < r < 2.9  # legs at scan height, about 0.18 m around the centre


def test_does_not_see_a_curb(make_world) -> None:
    env = SimEnv(
        make_world([{"kind": "curb", "x": 3.0, "y": 0.0, "yaw": math.pi / 2, "length": 4.0}]),
        render=False,
    )
    scan = env.observation().scan
    assert scan is not None
    assert not np.isfinite(scan.ranges).any()  # nothing else in this world
    gt = env.ground_truth()
    curbs = [o for o in gt.obstacles if o.kind == "curb"]
    assert len(curbs) == 1 and abs(curbs[0].height - 0.12) < 1e-6  # ground truth still has it


def test_curb_in_front_of_a_fence_reads_as_the_fence(make_world) -> None:
    obstacles = [
        {"kind": "curb", "x": 2.0, "y": 0.0, "yaw": math.pi / 2, "length": 4.0},
        {"kind": "fence", "x": 5.0, "y": 0.0, "yaw": math.pi / 2, "length": 4.0},
    ]
    env = SimEnv(make_world(obstacles), render=False)
    assert 4.9 < _ahead(env) < 5.0


def test_scan_is_in_the_robot_frame(make_world) -> None:
    env = SimEnv(
        make_world(
            people=[{"state": "standing", "path": [{"x": 0.0, "y": 3.0}]}],
            start={"x": 0.0, "y": 0.0, "yaw": math.pi / 2},
        ),
        render=False,
    )
    assert 2.75 < _ahead(env) < 2.9  # robot turned to face the person at +y


def test_cast_rays_matches_geometry() -> None:
    seg = np.array([[2.0, -1.0, 2.0, 1.0]])  # wall x = 2
    circ = np.array([[0.0, -3.0, 0.5]])  # disc below
    ang = np.array([0.0, math.atan2(1.0, 2.0), -math.pi / 2, math.pi])
    r = cast_rays(np.zeros(2), ang, seg, circ, 20.0)
    np.testing.assert_allclose(r[:3], [2.0, math.hypot(2.0, 1.0), 2.5], atol=1e-9)
    assert math.isinf(r[3])
