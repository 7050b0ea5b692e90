"""The socially aware DWA's behaviour: window, arcs, soc, LiDAR admissibility, stops, projection."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.errors import PlanningError
from vilam_viz.planning import (
    DwaPlanner,
    PlannerConfig,
    PlanResult,
    goal_in_robot_frame,
    make_planner,
    planner_presets,
)
from vilam_viz.planning.costs import project_rollouts
from vilam_viz.planning.rollout import rollout, rollout_times
from vilam_viz.planning.window import dynamic_window, sample_window
from vilam_viz.robot import RobotConfig
from vilam_viz.types import LaserScan2D, Pose2D, Twist2D

CAM = CameraModel.from_config(CameraConfig())


def _index(res: PlanResult, v: float, w: float) -> int:
    hits = np.flatnonzero((res.samples[:, 0] == v) & (res.samples[:, 1] == w))
    assert hits.size, f"({v}, {w}) not sampled"
    return int(hits[0])


def _in_footprint(traj: np.ndarray, point: np.ndarray, fp_half: tuple[float, float]) -> np.ndarray:
    c, s = np.cos(traj[:, 2]), np.sin(traj[:, 2])
    dx, dy = point[0] - traj[:, 0], point[1] - traj[:, 1]
    return (np.abs(c * dx + s * dy) <= fp_half[0]) & (np.abs(c * dy - s * dx) <= fp_half[1])


# --- dynamic window and rollouts -------------------------------------------------------------


def test_window_is_reachable_within_limits_and_holds_zero_and_current() -> None:
    robot = RobotConfig()
    cur = Twist2D(0.137, -0.213)
    win = dynamic_window(cur, robot, 0.1)
    np.testing.assert_allclose(win, [0.0, 0.437, -0.813, 0.387])
    s = sample_window(win, cur, 11, 21)
    assert s.shape == (231, 2)
    assert np.any((s[:, 0] == 0.0) & (s[:, 1] == 0.0))  # the exact stop
    assert np.any((s[:, 0] == cur.v) & (s[:, 1] == cur.w))  # keep the current command
    assert s[:, 0].min() >= 0.0 and s[:, 0].max() <= 0.437 + 1e-12
    assert len(np.unique(s[:, 0])) == 11 and len(np.unique(s[:, 1])) == 21


def test_window_beyond_the_limits_clips_to_the_nearest_limit() -> None:
    win = dynamic_window(Twist2D(1.6, 0.0), RobotConfig(), 0.1)  # odometry overshoot
    assert win[:2] == (1.0, 1.0)
    win = dynamic_window(Twist2D(0.0, 0.0), RobotConfig(), 1.0)  # a long period: all of V_s
    assert win == (0.0, 1.0, -2.0, 2.0)


def test_arcs_are_exact_unicycle_solutions() -> None:
    samples = np.array([[1.0, 0.0], [0.5, 1e-300], [0.8, 1.3], [-0.4, -2.0], [0.0, 1.0]])
    times = rollout_times(3.0, 30)
    traj = rollout(samples, times)
    np.testing.assert_allclose(traj[0, :, 0], times)  # straight, exactly
    assert np.all(traj[0, :, 1] == 0.0) and np.all(np.abs(traj[1, :, 1]) < 1e-290)
    np.testing.assert_allclose(traj[4, :, :2], 0.0)  # turning on the spot
    # Against a fine numerical integration of x' = v cos θ, y' = v sin θ, θ' = ω.
    dt = 1e-4
    state = np.zeros((len(samples), 3))
    k_next, out = 0, np.zeros_like(traj)
    for step in range(1, round(3.0 / dt) + 1):
        th_mid = state[:, 2] + 0.5 * dt * samples[:, 1]
        state = state + dt * np.stack(
            [samples[:, 0] * np.cos(th_mid), samples[:, 0] * np.sin(th_mid), samples[:, 1]], -1
        )
        if k_next < 30 and abs(step * dt - times[k_next]) < 0.5 * dt:
            out[:, k_next] = state
            k_next += 1
    np.testing.assert_allclose(traj, out, atol=1e-6)


# --- the social cost ---------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(480, 640), (48, 64)])
def test_straight_path_over_a_hot_stripe_costs_the_stripes_value(shape: tuple[int, int]) -> None:
    h = shape[0]
    A = np.full(shape, 0.2, dtype=np.float32)
    rows = slice(30 * h // 48, 34 * h // 48)  # image rows 300..340: ground about 2.2-2.7 m ahead
    A[rows] = 0.7
    res = make_planner("social_paper").plan((6.0, 0.0), Twist2D(1.0, 0.0), attention=A, camera=CAM)
    fast, slow = _index(res, 1.0, 0.0), _index(res, 0.7, 0.0)
    # The fast straight path crosses the stripe's image rows; the slow one stops short of them.
    assert np.any((res.pixels[fast, :, 1] > 302) & (res.pixels[fast, :, 1] < 338))
    assert np.nanmax(res.pixels[slow, :, 1]) > 345
    assert res.costs["soc"][fast] == pytest.approx(0.7, abs=1e-6)
    assert res.costs["soc"][slow] == pytest.approx(0.2, abs=1e-6)


def test_turns_toward_the_goal_on_a_cold_map() -> None:
    planner = make_planner("social_paper")
    cold = np.zeros((12, 16), dtype=np.float32)
    left = planner.plan((3.0, 3.0), Twist2D(0.8, 0.0), attention=cold, camera=CAM)
    right = planner.plan((3.0, -3.0), Twist2D(0.8, 0.0), attention=cold, camera=CAM)
    ahead = planner.plan((6.0, 0.0), Twist2D(0.8, 0.0), attention=cold, camera=CAM)
    assert left.command.w > 0.3 and right.command.w < -0.3
    assert ahead.command.w == 0.0 and ahead.command.v == pytest.approx(1.0)
    assert np.all(left.costs["soc"] == 0.0)


def test_turns_away_from_a_hot_region_that_the_lidar_baseline_ignores() -> None:
    A = np.zeros((48, 64), dtype=np.float32)
    A[:, :40] = 1.0  # everything left of and straight ahead of the robot is "crowded"
    social = make_planner("social_paper").plan(
        (6.0, 0.0), Twist2D(0.8, 0.0), attention=A, camera=CAM
    )
    lidar = make_planner("dwa_lidar").plan((6.0, 0.0), Twist2D(0.8, 0.0), camera=CAM)
    assert social.command.w < 0.0  # veers right, into the cold part of the image
    assert social.costs["soc"][social.chosen] == 0.0
    assert social.costs["soc"][_index(social, social.command.v, 0.0)] == 1.0
    assert lidar.command.w == 0.0  # the baseline drives straight at the goal
    assert "soc" not in lidar.costs


def test_outside_image_policies() -> None:
    A = np.full((12, 16), 0.5, dtype=np.float32)
    base = PlannerConfig(weights={"goal": 1.0, "soc": 1.0})

    def plan(**social: object) -> PlanResult:
        cfg = base.model_copy(update={"social": base.social.model_copy(update=social)})
        return DwaPlanner(cfg).plan((3.0, 0.0), Twist2D(0.0, 0.0), attention=A, camera=CAM)

    # From rest every rollout ends within 0.9 m: below the image or behind the camera.
    res = plan(outside_image="clamp", unseen_soc=0.25)
    assert not res.pixels_valid.any()
    seen = np.asarray(res.pixels_in_front.any(axis=1))  # rollouts that get ahead of the camera
    assert 0 < seen.sum() < len(seen)
    assert np.all(res.costs["soc"][seen] == 0.5) and np.all(res.costs["soc"][~seen] == 0.25)
    assert np.all(plan(outside_image="ignore", unseen_soc=0.25).costs["soc"] == 0.25)
    filled = plan(outside_image="fill", fill_value=0.9).costs["soc"]
    assert np.all(filled[seen] == 0.9) and np.all(filled[~seen] == 0.0)
    behind = plan(outside_image="ignore", behind_camera="fill", fill_value=0.8).costs["soc"]
    assert np.all(behind == 0.8)


# --- LiDAR admissibility -----------------------------------------------------------------------


def test_candidates_through_a_lidar_point_are_inadmissible() -> None:
    point = np.array([[1.5, 0.0]])
    planner = make_planner("dwa_lidar")
    res = planner.plan((6.0, 0.0), Twist2D(0.5, 0.0), scan=point)
    half = (planner.footprint.half_length, planner.footprint.half_width)
    for i in range(len(res.samples)):
        inside = _in_footprint(res.trajectories[i], point[0], half)
        assert res.admissible[i] == (not inside.any())
        if inside.any():
            assert res.hit_step[i] == int(np.argmax(inside))
    straight = res.samples[:, 1] == 0.0
    assert not res.admissible[straight & (res.samples[:, 0] >= 0.4)].any()
    assert res.admissible[straight & (res.samples[:, 0] <= 0.2)].all()
    chosen = res.chosen_trajectory
    assert chosen is not None and not _in_footprint(chosen, point[0], half).any()
    # A LaserScan2D with the same return gives the same answer.
    scan = LaserScan2D(0, np.array([1.5], dtype=np.float32), 0.0, 0.01, 0.1, 30.0)
    again = planner.plan((6.0, 0.0), Twist2D(0.5, 0.0), scan=scan)
    np.testing.assert_array_equal(again.admissible, res.admissible)


def test_no_admissible_candidate_brakes_and_says_why() -> None:
    ys = np.linspace(-3, 3, 200)
    wall = np.stack([np.full_like(ys, 1.2), ys], 1)  # too close to stop from 1 m/s in one period
    res = make_planner("social").plan(
        (6.0, 0.0), Twist2D(1.0, 0.4), attention=np.zeros((4, 4)), camera=CAM, scan=wall
    )
    assert not res.ok and res.chosen == -1 and not res.admissible.any()
    assert res.command.v == pytest.approx(0.7) and res.command.w == 0.0  # brake at the limits
    assert "no admissible" in res.reason and "LiDAR" in res.reason
    inside = make_planner("social").plan(
        (6.0, 0.0), Twist2D(0.2, 0.0), attention=np.zeros((4, 4)), camera=CAM, scan=[[0.3, 0.1]]
    )
    assert not inside.ok and inside.command == Twist2D(0.0, 0.0)
    assert "inside the footprint now" in inside.reason


def test_braking_test_admits_far_hits_only_when_the_robot_can_stop() -> None:
    ys = np.linspace(-3, 3, 200)
    wall = np.stack([np.full_like(ys, 1.6), ys], 1)
    cfg = PlannerConfig(collision_horizon_s=0.3, w_samples=1)
    quick = DwaPlanner(cfg).plan((6.0, 0.0), Twist2D(1.0, 0.0), scan=wall)
    assert (quick.hit_step > 3).all() and quick.admissible.all()  # hits after 0.3 s, can stop
    sluggish = cfg.model_copy(update={"robot": RobotConfig(a_max=0.3)})
    slow = DwaPlanner(sluggish).plan((6.0, 0.0), Twist2D(1.0, 0.0), scan=wall)
    assert (slow.hit_step > 3).all() and not slow.admissible.any()
    assert "cannot brake" in slow.reason


# --- projection and results --------------------------------------------------------------------


def test_projected_pixels_match_the_camera_model() -> None:
    cam = CameraModel.from_config(CameraConfig(pitch=0.2, yaw=0.1, x=0.3, y=0.05, z=0.7))
    res = make_planner("social").plan(
        (4.0, 1.0), Twist2D(0.9, 0.3), attention=np.zeros((8, 8)), camera=cam
    )
    uv, valid = cam.project_ground(res.trajectories[..., :2])
    np.testing.assert_array_equal(res.pixels_valid, valid)
    assert valid.sum() > 100 and (~valid).sum() > 100
    np.testing.assert_allclose(res.pixels[valid], uv[valid], rtol=1e-10, atol=1e-8)
    # The ground point on the optical axis lands on the principal point.
    level = CameraModel.from_config(CameraConfig(pitch=0.25))
    x_axis = 0.35 + 0.6 / np.tan(0.25)
    u, v, front, inside = project_rollouts(np.array([x_axis, -1.0]), np.array([0.0, 0.0]), level)
    np.testing.assert_allclose([u[0], v[0]], [320.0, 240.0], atol=1e-9)
    assert front[0] and inside[0] and not front[1] and not inside[1]
    behind = ~res.pixels_in_front
    assert behind.any() and np.isnan(res.pixels[behind]).all()  # no pixel behind the camera


def test_result_is_immutable_and_complete() -> None:
    res = make_planner("dwa_lidar").plan(
        (2.0, 1.0), Twist2D(0.3, 0.1), camera=CAM, scan=[[2.0, -1.0]]
    )
    assert res.samples.shape == (231, 2) and res.trajectories.shape == (231, 30, 3)
    assert res.pixels.shape == (231, 30, 2) and res.pixels_valid.shape == (231, 30)
    assert set(res.costs) >= {"goal", "goal_distance", "goal_heading", "clearance", "velocity"}
    assert all(c.shape == (231,) for c in res.costs.values())
    j = sum(b * res.costs[k] for k, b in res.weights.items())
    np.testing.assert_allclose(res.total, j)
    assert res.total[res.chosen] == res.total[res.admissible].min()
    assert res.command == Twist2D(*res.samples[res.chosen]) and res.reason == ""
    assert res.plan_time_s > 0
    with pytest.raises(ValueError):
        res.samples[0, 0] = 9.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.chosen = 3  # type: ignore[misc]


def test_goal_from_world_frame() -> None:
    g = goal_in_robot_frame((1.0, 5.0), Pose2D(1.0, 2.0, np.pi / 2))
    np.testing.assert_allclose(g, [3.0, 0.0], atol=1e-12)
    g = goal_in_robot_frame(Pose2D(0.0, 0.0, 0.0), Pose2D(1.0, 1.0, np.pi))
    np.testing.assert_allclose(g, [1.0, 1.0], atol=1e-12)


# --- configuration and factory -----------------------------------------------------------------


def test_presets_build_and_plan() -> None:
    assert {"dwa_lidar", "social"} <= set(planner_presets())
    A = np.random.default_rng(0).random((12, 16)).astype(np.float32)
    for name in planner_presets():
        res = make_planner(name).plan(
            (4.0, 0.5), Twist2D(0.5, 0.0), attention=A, camera=CAM, scan=[[3.0, 2.0]]
        )
        assert res.ok and res.method == name
        v_lo, v_hi, w_lo, w_hi = res.window
        assert v_lo <= res.command.v <= v_hi and w_lo <= res.command.w <= w_hi


def test_factory_errors_name_the_choices(tmp_path: Path) -> None:
    with pytest.raises(PlanningError, match=r"unknown planner 'vilam'.*dwa_lidar.*social"):
        make_planner("vilam")
    assert make_planner("social", ["weights.soc=2.0"]).config.weights.soc == 2.0
    custom = tmp_path / "mine.yaml"
    custom.write_text("name: mine\nv_samples: 3\n")
    assert make_planner(custom).config.v_samples == 3
    with pytest.raises(PlanningError, match="no attention map was given"):
        make_planner("social").plan((1.0, 0.0), Twist2D(0.0, 0.0), camera=CAM)
    with pytest.raises(PlanningError, match="goal"):
        make_planner("dwa_lidar").plan((np.nan, 0.0), Twist2D(0.0, 0.0))


def test_planner_imports_neither_torch_nor_rerun() -> None:
    code = "import sys, vilam_viz.planning; print(sorted({'torch', 'rerun'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
