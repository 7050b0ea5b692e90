"""Closed-loop episode metrics and the paper-style average over trials."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vilam_viz.groundtruth import GroundTruth, PersonGT
from vilam_viz.metrics.config import EpisodeMetricsConfig
from vilam_viz.metrics.episode import (
    EpisodeMetrics,
    EpisodeTrace,
    aggregate_episodes,
    episode_metrics,
    person_clearance,
    resample_polyline,
)

DT = 0.1


def straight(speed: float, duration: float, goal_x: float = 10.0, **kw) -> EpisodeTrace:
    t = np.arange(0, duration + 1e-9, DT)
    poses = np.stack([np.minimum(speed * t, goal_x), np.zeros_like(t), np.zeros_like(t)], axis=1)
    return EpisodeTrace(times_s=t, poses=poses, goal_xy=(goal_x, 0.0), **kw)


def test_success_time_length_and_frechet() -> None:
    tr = straight(1.0, 12.0)
    expert = np.stack([np.linspace(0, 10, 50), np.full(50, 0.4)], axis=1)
    m = episode_metrics(tr, expert)
    assert m.outcome == "success" and m.success
    assert m.time_to_goal_s == pytest.approx(9.5)  # within 0.5 m of the goal at x = 9.5
    assert m.duration_s == pytest.approx(9.5)
    assert m.path_length == pytest.approx(9.5)
    assert m.frechet_to_expert == pytest.approx(
        np.hypot(0.5, 0.4), abs=1e-9
    )  # the unfinished 0.5 m
    assert m.collisions == {} and m.min_person_distance is None


def test_collision_ends_the_episode_and_is_counted_by_kind() -> None:
    kinds: list[str | None] = [None] * 121
    kinds[30:34] = ["curb"] * 4  # one onset
    kinds[60:62] = ["person"] * 2
    m = episode_metrics(straight(1.0, 12.0, collisions=kinds))
    assert m.outcome == "collision" and not m.success
    assert m.first_collision == "curb"
    assert m.collisions == {"curb": 1, "person": 1}
    assert m.duration_s == pytest.approx(3.0) and m.time_to_goal_s is None
    assert m.path_length == pytest.approx(3.0)


def test_frozen_and_timeout() -> None:
    t = np.arange(0, 20, DT)
    stuck = np.stack(
        [np.minimum(t, 4.0), np.zeros_like(t), np.zeros_like(t)], axis=1
    )  # stops at 4 m
    frozen = episode_metrics(
        EpisodeTrace(times_s=t, poses=stuck, goal_xy=(10.0, 0.0), time_limit_s=20.0)
    )
    assert frozen.outcome == "frozen" and not frozen.success
    moving = episode_metrics(straight(0.2, 20.0))
    assert moving.outcome == "timeout" and moving.duration_s == pytest.approx(20.0)
    # the simulator's verdict wins over the tolerance
    assert episode_metrics(straight(1.0, 12.0, reached_goal=False)).outcome != "success"


def test_proxemics_with_a_person_walking_alongside() -> None:
    t = np.arange(0, 5 + 1e-9, DT)
    poses = np.stack([t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    people = np.full((len(t), 2, 3), np.nan)
    people[:, 0] = np.stack([t, np.full_like(t, 1.0), np.full_like(t, 0.3)], axis=1)  # beside, 1 m
    people[:20, 1] = (2.0, -9.0, 0.3)  # a far person that leaves after 2 s
    tr = EpisodeTrace(times_s=t, poses=poses, goal_xy=(50.0, 0.0), people=people)
    m = episode_metrics(tr)
    clearance = 1.0 - 0.67 / 2 - 0.3  # footprint edge to body circle
    assert m.min_person_distance == pytest.approx(clearance)
    assert m.time_in_personal_s == pytest.approx(5.0) and m.time_in_intimate_s == pytest.approx(5.0)
    centre = episode_metrics(tr, cfg=EpisodeMetricsConfig(person_distance="centre"))
    assert centre.min_person_distance == pytest.approx(1.0)
    assert centre.time_in_personal_s == pytest.approx(5.0) and centre.time_in_intimate_s == 0.0


def test_clearance_in_front_and_inside() -> None:
    cfg = EpisodeMetricsConfig()
    poses = np.array([[0.0, 0.0, np.pi / 2], [0.0, 0.0, 0.0]])
    people = np.array([[[0.0, 2.0, 0.25]], [[0.1, 0.0, 0.25]]])
    got = person_clearance(poses, people, cfg)
    assert got[0] == pytest.approx(2.0 - 0.99 / 2 - 0.25)  # straight ahead of a robot facing +y
    assert got[1] < 0  # overlapping
    assert person_clearance(poses, np.zeros((2, 0, 3)), cfg).tolist() == [np.inf, np.inf]


def test_jerk_of_a_quadratic_speed_profile() -> None:
    t = np.arange(0, 4 + 1e-9, DT)
    v = 0.05 * t**2  # d²v/dt² = 0.1
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * DT)])
    tr = EpisodeTrace(
        times_s=t,
        poses=np.stack([x, np.zeros_like(t), np.zeros_like(t)], axis=1),
        goal_xy=(100.0, 0.0),
        twists=np.stack([v, 0.3 * t], axis=1),
    )
    m = episode_metrics(tr)
    assert m.jerk_linear == pytest.approx(0.1) and m.jerk_angular == pytest.approx(0.0, abs=1e-9)


def test_from_ground_truth_and_json_round_trip() -> None:
    records = []
    for k in range(40):
        x = 0.25 * k
        records.append(
            GroundTruth(
                stamp_ns=5_000_000_000 + k * 100_000_000,
                scenario="s2",
                robot=(x, 0.0, 0.0),
                robot_twist=(2.5, 0.0),
                goal=(20.0, 0.0),
                people=[PersonGT(1, x + 3.0, 0.0, 0.0, 0.0, 0.3)] if k < 30 else [],
                collision="curb" if k >= 35 else None,
            )
        )
    tr = EpisodeTrace.from_ground_truth(records, time_limit_s=60.0)
    assert tr.goal_xy == (20.0, 0.0) and tr.people is not None and tr.people.shape == (40, 1, 3)
    m = episode_metrics(tr)
    assert m.outcome == "collision" and m.first_collision == "curb"
    assert m.duration_s == pytest.approx(3.5)
    assert m.min_person_distance == pytest.approx(3.0 - 0.99 / 2 - 0.3)
    back = EpisodeMetrics.from_dict(json.loads(json.dumps(m.to_dict())))
    assert back == m


def test_aggregate_includes_failed_trials_like_the_paper() -> None:
    ok1 = episode_metrics(straight(1.0, 12.0))  # 9.5 s
    ok2 = episode_metrics(straight(0.5, 25.0))  # 19.0 s
    kinds: list[str | None] = [None] * 121
    kinds[20] = "curb"
    crash = episode_metrics(straight(1.0, 12.0, collisions=kinds, time_limit_s=60.0))  # 2.0 s
    eps = [ok1, ok2, crash]
    a = aggregate_episodes(eps)
    assert a["success_rate"] == pytest.approx(200 / 3)
    assert a["time_to_goal_s"] == pytest.approx((9.5 + 19.0 + 2.0) / 3)
    assert a["time_to_goal_successful_s"] == pytest.approx((9.5 + 19.0) / 2)
    assert a["collisions"] == {"person": 0, "obstacle": 0, "curb": 1}
    assert a["outcomes"]["collision"] == 1 and a["n_trials"] == 3
    assert aggregate_episodes(eps, failed_time="exclude")["time_to_goal_s"] == pytest.approx(14.25)
    assert aggregate_episodes(eps, failed_time="time_limit")["time_to_goal_s"] == pytest.approx(
        (9.5 + 19.0 + 60.0) / 3
    )
    json.dumps(a, allow_nan=False)


def test_resample_polyline() -> None:
    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    r = resample_polyline(p, 0.25)
    assert len(r) == 9 and r[-1].tolist() == [1.0, 1.0]
    assert np.allclose(np.linalg.norm(np.diff(r, axis=0), axis=1), 0.25)
    assert len(resample_polyline(np.zeros((5, 2)), 0.1)) == 1
