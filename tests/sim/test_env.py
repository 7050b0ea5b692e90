"""SimEnv: closed-loop stepping, exact collisions (curb, box, person), limits, goal, time-out, freezing, lazy images."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vilam_viz.errors import SimError
from vilam_viz.sim.env import SimEnv
from vilam_viz.types import Twist2D


def _drive(env: SimEnv, cmd: Twist2D, max_steps: int = 200):
    info = None
    for _ in range(max_steps):
        obs, done, info = env.step(cmd)
        if done:
            return obs, info
    raise AssertionError(f"episode did not end; last info {info}")


@pytest.mark.parametrize(
    ("spec", "kind"),
    [
        (
            {
                "obstacles": [
                    {"kind": "curb", "x": 3.0, "y": 0.0, "yaw": math.pi / 2, "length": 4.0}
                ]
            },
            "curb",
        ),
        ({"obstacles": [{"kind": "box", "x": 3.0, "y": 0.0}]}, "obstacle"),
        ({"people": [{"state": "standing", "path": [{"x": 3.0, "y": 0.0}]}]}, "person"),
    ],
)
def test_driving_straight_in_collides(make_world, spec, kind: str) -> None:
    env = SimEnv(make_world(**spec), render=False)
    obs, info = _drive(env, Twist2D(0.6, 0.0))
    assert info.collision == kind and info.done and info.outcome == f"collision:{kind}"
    assert obs.ground_truth is not None and obs.ground_truth.collision == kind
    front = obs.pose.x + 0.5 * env.cfg.robot.length
    assert 2.4 < front < 2.9  # the bumper is at the obstacle's near face, not before, not through


def test_curb_collision_although_lidar_never_saw_it(make_world) -> None:
    env = SimEnv(
        make_world([{"kind": "curb", "x": 3.0, "y": 0.0, "yaw": math.pi / 2, "length": 4.0}])
    )
    seen = []
    for _ in range(100):
        obs, done, info = env.step(Twist2D(0.6, 0.0))
        assert obs.scan is not None
        seen.append(np.isfinite(obs.scan.ranges).any())
        if done:
            break
    assert info.collision == "curb" and not any(seen)


def test_passing_beside_obstacles_is_no_collision(make_world) -> None:
    env = SimEnv(
        make_world(
            [
                {"kind": "box", "x": 3.0, "y": 0.9},
                {"kind": "curb", "x": 5.0, "y": -0.75, "length": 2.0},
            ]
        ),
        render=False,
    )
    _, info = _drive(env, Twist2D(1.0, 0.0))
    assert info.goal_reached and info.collision is None


def test_limits_and_kinematics(make_world) -> None:
    env = SimEnv(make_world(), render=False)
    r = env.cfg.robot
    obs, _, info = env.step(Twist2D(5.0, 9.0))
    assert obs.velocity is not None
    assert obs.velocity.v == pytest.approx(r.a_max * env.dt)  # acceleration limit
    assert obs.velocity.w == pytest.approx(r.alpha_max * env.dt)
    assert len(info.odometry) == env.substeps and info.odometry[-1].stamp_ns == obs.stamp_ns
    for _ in range(20):
        obs, _, _ = env.step(Twist2D(5.0, 9.0))
    assert obs.velocity.v == pytest.approx(r.v_max) and obs.velocity.w == pytest.approx(r.w_max)
    assert obs.command == Twist2D(5.0, 9.0)  # what was asked, before limits


def test_goal_timeout_and_freezing(make_world) -> None:
    env = SimEnv(make_world(), render=False)
    _, info = _drive(env, Twist2D(1.0, 0.0))
    assert info.goal_reached and info.distance_to_goal <= env.cfg.goal_tolerance
    with pytest.raises(SimError):
        env.step(Twist2D(0.0, 0.0))
    env = SimEnv(make_world(freeze_s=2.0), render=False)
    _, info = _drive(env, Twist2D(0.0, 0.0))
    assert info.frozen and not info.timeout and info.t == pytest.approx(2.0, abs=0.11)
    env = SimEnv(make_world(timeout_s=1.0, freeze_s=30.0), render=False)
    _, info = _drive(env, Twist2D(0.2, 0.0))
    assert info.timeout and info.t == pytest.approx(1.0)


def test_images_render_only_on_demand(make_world) -> None:
    env = SimEnv(make_world(people=[{"state": "standing", "path": [{"x": 4.0, "y": 0.0}]}]))
    obs = env.reset()
    for _ in range(3):
        obs, _, _ = env.step(Twist2D(0.3, 0.0))
    assert env._renderer is None  # nothing rendered yet
    rgb = obs.image.rgb()
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert obs.image.rgb() is rgb  # rendered once
    blind = SimEnv(make_world(), render=False)
    with pytest.raises(SimError, match="render=False"):
        blind.reset().image.rgb()


def test_reset_replays_the_same_trial() -> None:
    env = SimEnv(4, seed=2, render=False, scan=False)
    a = [env.step(env.expert_command())[0].pose for _ in range(30)]
    env.reset()
    b = [env.step(env.expert_command())[0].pose for _ in range(30)]
    assert a == b
    env.reset(seed=3)
    c = [env.step(env.expert_command())[0].pose for _ in range(30)]
    assert c != a


def test_observation_frame_fields() -> None:
    env = SimEnv(2, seed=0, render=False)
    obs = env.reset()
    assert obs.camera is not None and obs.camera.width == 640 and obs.camera.height == 480
    assert obs.goal is not None and obs.ground_truth is not None and obs.scan is not None
    assert obs.ground_truth.goal == pytest.approx((obs.goal.x, obs.goal.y), abs=1e-3)
    assert len(obs.scan.ranges) == env.cfg.lidar.beams
    assert obs.recording_id == "sim:scenario2:seed0"
    kinds = {o.kind for o in obs.ground_truth.obstacles}
    assert {"fence", "curb"} <= kinds
