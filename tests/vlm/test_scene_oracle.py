"""The scene-aware oracle `oracle-scene-v1` (a stand-in for the VLM) on hand-made ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.groundtruth import GroundTruth, ObstacleGT, PersonGT
from vilam_viz.vlm.config import FrontierConfig, OracleConfig, SceneOracleConfig, settings_id
from vilam_viz.vlm.oracle import oracle_scores
from vilam_viz.vlm.scene_oracle import scene_scores, scene_terms

FR = FrontierConfig(near=1.5, far=5.0, center_width=1.2, side_width=2.0, horizon_s=3.0)
SCENE = OracleConfig(model="oracle-scene-v1")
PEOPLE_ONLY = OracleConfig()
CAM = CameraModel.from_config(CameraConfig())
ROBOT = (10.0, 5.0, math.pi / 2)  # facing world +y, so robot-left is world -x


def _world(xr: float, yr: float) -> tuple[float, float]:
    x, y, yaw = ROBOT
    return x + math.cos(yaw) * xr - math.sin(yaw) * yr, y + math.sin(yaw) * xr + math.cos(yaw) * yr


def _box(i: int, kind: str, x0: float, x1: float, y0: float, y1: float, h: float) -> ObstacleGT:
    """An axis-aligned robot-frame rectangle as a world-frame footprint (counter-clockwise)."""
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return ObstacleGT(i, kind, [_world(x, y) for x, y in corners], h)  # type: ignore[arg-type]


def _person(i: int, xr: float, yr: float, vxr: float, vyr: float, r: float = 0.3) -> PersonGT:
    x, y = _world(xr, yr)
    ox, oy = _world(0.0, 0.0)
    vx, vy = np.subtract(_world(vxr, vyr), (ox, oy))
    return PersonGT(i, x, y, float(vx), float(vy), r)


def _gt(obstacles: list[ObstacleGT], people: list[PersonGT] | None = None) -> GroundTruth:
    return GroundTruth(0, "test", ROBOT, (0.0, 0.0), None, people or [], obstacles)


CURB_ACROSS_CENTRE = _box(0, "curb", 3.0, 3.3, -0.9, 0.9, 0.12)  # 0.12 m, below the LiDAR plane


def test_curb_across_the_centre_scores_high_and_the_open_frontiers_low() -> None:
    t = scene_terms(_gt([CURB_ACROSS_CENTRE]), FR, SCENE, CAM)
    assert t.hazard.center == 1.0
    assert t.scores.center == pytest.approx(1.0)
    # it reaches 0.3 m into each side frontier: a 1.7 m lane stays free there
    assert t.hazard.left == t.hazard.right == 0.0
    assert t.scores.left == t.scores.right == 0.0
    # a curb is a hazard, not an obstacle above the LiDAR plane
    assert tuple(t.obstacle) == (0.0, 0.0, 0.0)


def test_a_kerb_running_beside_the_path_does_not_mark_the_frontier_along_it() -> None:
    kerb = _box(0, "curb", 0.5, 9.0, -1.0, -0.7, 0.12)  # along x, just right of the centre
    t = scene_terms(_gt([kerb]), FR, SCENE, CAM)
    assert t.hazard.center == 0.0  # the centre frontier passes along it untouched
    assert t.hazard.right == 0.0  # inside the right frontier's edge, a 1.6 m lane stays free
    assert tuple(t.scores) == (0.0, 0.0, 0.0)
    # the same kerb turned across the path blocks the centre
    across = _box(0, "curb", 3.0, 3.3, -1.0, 1.0, 0.12)
    assert scene_scores(_gt([across]), FR, SCENE, CAM).center == pytest.approx(1.0)


def test_an_obstacle_narrowing_a_lane_is_graded_by_the_width_left() -> None:
    # a box 0.29 m into the centre frontier from the right: on the 5 cm grid (cells centred at
    # ..., -0.325, -0.275, ...) that leaves the 18 cells from -0.3 to 0.6 m, a 0.9 m lane
    box = _box(0, "box", 3.0, 3.4, -0.9, -0.31, 0.9)
    t = scene_terms(_gt([box]), FR, SCENE, CAM)
    sc = SceneOracleConfig()
    need = sc.robot_width_m + 2 * sc.comfort_m
    assert t.obstacle.center == pytest.approx((need - 0.9) / (need - sc.robot_width_m), abs=1e-9)
    assert t.hazard.center == 0.0


def test_what_is_occluded_or_outside_the_image_is_not_seen() -> None:
    person = _person(0, 4.0, 0.0, 0.0, 0.0)  # standing in the centre frontier
    seen = scene_terms(_gt([CURB_ACROSS_CENTRE], [person]), FR, SCENE, CAM)
    assert seen.hazard.center == 1.0 and seen.people.center == pytest.approx(1.0)
    # a 2 m high wall panel 0.1 m thick across the whole view at x = 2 m hides both
    wall = _box(1, "wall", 2.0, 2.1, -6.0, 6.0, 2.0)
    hidden = scene_terms(_gt([CURB_ACROSS_CENTRE, wall], [person]), FR, SCENE, CAM)
    assert hidden.hazard.center == 0.0
    assert hidden.people.center == 0.0
    assert hidden.obstacle.center == 1.0  # the wall itself is what the camera sees
    # a curb far to the side (outside the field of view) is not seen
    beside = _box(0, "curb", 1.6, 1.9, 2.0, 2.6, 0.12)  # 1.6 m ahead, 2-2.6 m left: ~55° off-axis
    assert scene_terms(_gt([beside]), FR, SCENE, CAM).hazard.left == 0.0
    # a person out of view, about to walk into the left frontier: the people-only oracle counts
    # them, the scene oracle does not
    walker = _person(0, 2.0, 4.5, 0.0, -1.0)  # 70° off-axis, the image shows ±27.5°
    assert oracle_scores(_gt([], [walker]), FR, PEOPLE_ONLY).left > 0.5
    assert scene_terms(_gt([], [walker]), FR, SCENE, CAM).people.left == 0.0


def _u_fence(back: bool) -> list[ObstacleGT]:
    arms = [
        _box(0, "fence", 1.0, 6.5, 0.775, 0.825, 1.0),
        _box(1, "fence", 1.0, 6.5, -0.825, -0.775, 1.0),
    ]
    return [*arms, _box(2, "fence", 6.45, 6.5, -0.825, 0.825, 1.0)] if back else arms


def test_a_fence_dead_end_scores_high() -> None:
    closed = scene_terms(_gt(_u_fence(back=True)), FR, SCENE, CAM)
    assert closed.dead_end.center == 1.0
    # the arms lie outside the centre frontier and the back beyond its far edge: only the dead
    # end term marks it
    assert closed.obstacle.center == 0.0
    assert closed.scores.center == pytest.approx(SCENE.scene.w_dead_end)
    assert closed.scores.center >= 0.7
    open_ = scene_terms(_gt(_u_fence(back=False)), FR, SCENE, CAM)
    assert open_.dead_end.center == 0.0
    assert open_.scores.center == 0.0


def test_people_term_equals_the_people_only_oracle_without_static_objects() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        people = [
            _person(
                i,
                float(rng.uniform(2.0, 6.0)),
                float(rng.uniform(-1.0, 1.0)),
                float(rng.uniform(-1, 1)),
                float(rng.uniform(-1.5, 1.5)),
            )
            for i in range(int(rng.integers(1, 4)))
        ]
        gt = _gt([], people)
        expected = oracle_scores(gt, FR, PEOPLE_ONLY)
        t = scene_terms(gt, FR, SCENE, CAM)
        np.testing.assert_allclose(tuple(t.people), tuple(expected), atol=1e-12)
        np.testing.assert_allclose(tuple(t.scores), tuple(expected), atol=1e-12)


def test_oracle_scores_dispatches_on_the_model_and_settings_follow_it() -> None:
    gt = _gt([CURB_ACROSS_CENTRE], [_person(0, 4.0, 1.5, 0.0, 0.0)])
    assert oracle_scores(gt, FR, SCENE, CAM) == scene_scores(gt, FR, SCENE, CAM)
    assert oracle_scores(gt, FR, SCENE) == scene_scores(gt, FR, SCENE, CAM)  # default camera
    assert oracle_scores(gt, FR, PEOPLE_ONLY).center == 0.0  # people only: the curb is unseen
    # the people-only oracle's cache settings do not depend on the scene section
    other = SceneOracleConfig(w_hazard=0.5)
    assert settings_id(FR, PEOPLE_ONLY) == settings_id(
        FR, PEOPLE_ONLY.model_copy(update={"scene": other})
    )
    assert settings_id(FR, SCENE) != settings_id(FR, SCENE.model_copy(update={"scene": other}))


def test_weights_combine_by_noisy_or() -> None:
    cfg = SCENE.model_copy(update={"scene": SceneOracleConfig(w_people=0.5, w_hazard=0.6)})
    gt = _gt([CURB_ACROSS_CENTRE], [_person(0, 4.0, 0.0, 0.0, 0.0)])
    t = scene_terms(gt, FR, cfg, CAM)
    assert t.people.center == pytest.approx(1.0) and t.hazard.center == 1.0
    assert t.dead_end.center == 1.0  # the curb also closes the centre lane
    assert t.scores.center == pytest.approx(1 - (1 - 0.5) * (1 - 0.6) * (1 - 0.7))
    person_only = _gt([], [_person(0, 4.0, 0.0, 0.0, 0.0)])
    assert scene_scores(person_only, FR, cfg, CAM).center == pytest.approx(0.5)
