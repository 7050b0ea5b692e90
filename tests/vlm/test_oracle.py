"""The ground-truth oracle (stand-in for the VLM): constant-velocity people vs the frontiers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vilam_viz.groundtruth import GroundTruth, PersonGT
from vilam_viz.vlm.config import FrontierConfig, OracleConfig
from vilam_viz.vlm.oracle import oracle_scores
from vilam_viz.vlm.people_oracle import people_in_robot_frame

FR = FrontierConfig(near=1.5, far=5.0, center_width=1.2, side_width=2.0, horizon_s=3.0)
OR = OracleConfig()
ROBOT = (10.0, 5.0, math.pi / 2)  # facing world +y, so robot-left is world -x


def _world(xr: float, yr: float) -> tuple[float, float]:
    """Robot-frame point to the world frame for ROBOT."""
    x, y, yaw = ROBOT
    return x + math.cos(yaw) * xr - math.sin(yaw) * yr, y + math.sin(yaw) * xr + math.cos(yaw) * yr


def _gt(*people: PersonGT) -> GroundTruth:
    return GroundTruth(0, "test", ROBOT, (0.0, 0.0), None, list(people))


def _person(i: int, xr: float, yr: float, vxr: float, vyr: float, r: float = 0.3) -> PersonGT:
    x, y = _world(xr, yr)
    ox, oy = _world(0.0, 0.0)
    vx, vy = np.subtract(_world(vxr, vyr), (ox, oy))
    return PersonGT(i, x, y, float(vx), float(vy), r)


def test_people_are_moved_into_the_robot_frame() -> None:
    pos, vel, rad = people_in_robot_frame(_gt(_person(0, 3.0, 4.0, 0.0, -1.0)))
    np.testing.assert_allclose(pos, [[3.0, 4.0]], atol=1e-12)
    np.testing.assert_allclose(vel, [[0.0, -1.0]], atol=1e-12)
    assert rad.tolist() == [0.3]


def test_person_walking_into_the_left_frontier_makes_it_the_most_crowded() -> None:
    # 4 m to the left, walking right at 1 m/s: enters the left frontier (y < 2.6 + r) after ~1.1 s
    s = oracle_scores(_gt(_person(0, 3.0, 4.0, 0.0, -1.0)), FR, OR)
    assert s.left > s.center > s.right == 0.0
    assert s.left > 0.6


def test_person_standing_in_the_centre_is_certain() -> None:
    s = oracle_scores(_gt(_person(0, 3.0, 0.0, 0.0, 0.0, r=0.25)), FR, OR)
    assert s.center == pytest.approx(1.0)
    assert s.left == s.right == 0.0  # 0.6 m to either edge > radius 0.25 + margin 0.3


def test_empty_scene_and_people_walking_away_score_zero() -> None:
    assert tuple(oracle_scores(_gt(), FR, OR)) == (0.0, 0.0, 0.0)
    behind = _person(0, -2.0, 0.0, -1.0, 0.0)  # behind the robot, walking away
    assert tuple(oracle_scores(_gt(behind), FR, OR)) == (0.0, 0.0, 0.0)


def test_a_farther_future_counts_less_and_more_people_count_more() -> None:
    soon = oracle_scores(_gt(_person(0, 3.0, -3.5, 0.0, 1.0)), FR, OR).right  # enters at ~0.6 s
    late = oracle_scores(_gt(_person(0, 3.0, -5.0, 0.0, 1.0)), FR, OR).right  # enters at ~2.1 s
    assert 1.0 >= soon > late > 0.0
    two = oracle_scores(
        _gt(_person(0, 3.0, -5.0, 0.0, 1.0), _person(1, 4.0, -5.0, 0.0, 1.0)), FR, OR
    ).right
    assert two > late  # noisy-OR: a second arriving person raises the likelihood


def test_horizon_limits_the_prediction() -> None:
    slow = _person(0, 3.0, 6.0, 0.0, -0.5)  # reaches the left frontier after ~6 s
    assert oracle_scores(_gt(slow), FR, OR).left == 0.0
    long = FR.model_copy(update={"horizon_s": 8.0})
    assert oracle_scores(_gt(slow), long, OR).left > 0.0
