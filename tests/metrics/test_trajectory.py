"""Open-loop metrics: frames, the human's future path, rollout Fréchet and the streaming queue."""

from __future__ import annotations

import numpy as np
import pytest

from vilam_viz.metrics.trajectory import (
    FutureFrechetQueue,
    command_error,
    human_future_path,
    interpolate_poses,
    path_length,
    rollout_frechet,
    rollout_frechets,
    to_robot_frame,
    to_world_frame,
)
from vilam_viz.types import Pose2D, Twist2D

V, W = 0.8, 0.4  # the "human" drives an arc


def arc_poses(t: np.ndarray, x0: float = 2.0, y0: float = -1.0, yaw0: float = 0.7) -> np.ndarray:
    """Exact unicycle poses for constant (V, W) starting at (x0, y0, yaw0)."""
    yaw = yaw0 + W * t
    x = x0 + V / W * (np.sin(yaw) - np.sin(yaw0))
    y = y0 - V / W * (np.cos(yaw) - np.cos(yaw0))
    return np.stack([x, y, yaw], axis=1)


def unicycle_rollout(times: np.ndarray, v: float, w: float) -> np.ndarray:
    return np.stack([v / w * np.sin(w * times), v / w * (1 - np.cos(w * times))], axis=1)


def test_frames_round_trip_and_known_values() -> None:
    pose = Pose2D(1.0, 2.0, np.pi / 2)
    assert to_robot_frame(np.array([1.0, 3.0]), pose) == pytest.approx([1.0, 0.0])
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(5, 4, 2))
    np.testing.assert_allclose(to_world_frame(to_robot_frame(pts, pose), pose), pts, atol=1e-12)


def test_interpolation_unwraps_yaw() -> None:
    stamps = np.array([0, 1_000_000_000])
    poses = np.array([[0.0, 0.0, np.pi - 0.1], [1.0, 0.0, -np.pi + 0.1]])
    mid = interpolate_poses(stamps, poses, np.array([500_000_000]))[0]
    assert mid[0] == pytest.approx(0.5)
    assert np.cos(mid[2]) == pytest.approx(-1.0)  # through pi, not through 0


def test_human_future_path_is_the_arc_in_the_robot_frame() -> None:
    t = np.arange(0, 10, 0.05)
    stamps = 1_700_000_000_000_000_000 + np.round(t * 1e9).astype(np.int64)
    poses = arc_poses(t)
    times = np.arange(1, 21) * 0.1
    t_now = stamps[40]
    human = human_future_path(stamps, poses, t_now, times)
    np.testing.assert_allclose(human, unicycle_rollout(times, V, W), atol=2e-3)
    # the same rollout scores ~0, a rollout shifted 0.25 m sideways scores 0.25
    assert rollout_frechet(unicycle_rollout(times, V, W), human) < 2e-3
    assert rollout_frechet(
        unicycle_rollout(times, V, W) + np.array([0.0, 0.25]), human
    ) == pytest.approx(0.25, abs=3e-3)


def test_future_is_cut_at_the_end_of_the_recording() -> None:
    t = np.arange(0, 3, 0.1)
    stamps = np.round(t * 1e9).astype(np.int64)
    poses = arc_poses(t)
    times = np.arange(1, 21) * 0.1
    human = human_future_path(stamps, poses, stamps[-6], times)  # 0.5 s before the end
    assert len(human) == 5
    assert np.isnan(rollout_frechet(unicycle_rollout(times, V, W), human[:1]))
    assert len(human_future_path(stamps, poses, stamps[-1], times)) == 0


def test_rollout_frechets_are_the_one_at_a_time_bits() -> None:
    """Several rollouts against one human path in one batched DP: each the same float as
    `rollout_frechet` alone, rollouts of other lengths cut as it cuts them, NaN below 2 samples."""
    rng = np.random.default_rng(3)
    times = np.arange(1, 31) * 0.1
    human = unicycle_rollout(times, V, W)[:27]  # cut by the end of a recording
    rollouts = [
        np.column_stack([unicycle_rollout(times, v, w), rng.normal(size=30)])  # (T, 3): x, y, yaw
        for v, w in ((0.8, 0.4), (0.5, -0.3), (1.1, 0.05), (0.2, 0.9))
    ]
    rollouts += [rng.normal(size=(12, 3)).cumsum(axis=0), rng.normal(size=(1, 3))]
    got = rollout_frechets(rollouts, human)
    want = [rollout_frechet(r, human) for r in rollouts]
    assert got[:-1] == want[:-1]  # exactly, not approximately
    assert np.isnan(got[-1]) and np.isnan(want[-1])
    assert got[0] < 2e-3 and got[1] > 0.1
    assert rollout_frechets([], human) == []


def test_command_error_and_path_length() -> None:
    assert command_error(Twist2D(0.5, -0.2), Twist2D(0.8, 0.3)) == pytest.approx((0.3, 0.5))
    assert command_error([1.0, 0.0], (1.0, 0.0)) == (0.0, 0.0)
    assert path_length(np.array([[0, 0], [3, 4], [3, 5]])) == pytest.approx(6.0)
    assert path_length(np.zeros((1, 2))) == 0.0


def test_streaming_queue_matches_batch_and_keeps_memory_flat() -> None:
    dt = 0.1
    t = np.arange(0, 60, dt)
    stamps = np.round(t * 1e9).astype(np.int64)
    poses = arc_poses(t)
    times = np.arange(1, 21) * dt  # 2 s horizon
    q = FutureFrechetQueue()
    results = []
    max_poses = 0
    for i, (s, p) in enumerate(zip(stamps, poses, strict=True)):
        q.push_pose(int(s), p)
        q.push_rollouts(
            i,
            int(s),
            {"a": unicycle_rollout(times, V, W), "b": unicycle_rollout(times, V, 0.1)},
            times,
        )
        results += q.pop_ready()
        max_poses = max(max_poses, len(q._stamps))
    n_ready = len(results)
    results += q.flush()
    assert [r.frame for r in results] == list(range(len(t)))
    assert n_ready == len(t) - 20  # the last 2 s of frames wait for the flush
    assert max_poses <= 23  # a horizon's worth of poses, not the whole recording
    for r in results[::37]:
        human = human_future_path(stamps, poses, r.stamp_ns, times)
        assert r.frechet["a"] == pytest.approx(
            rollout_frechet(unicycle_rollout(times, V, W), human)
        )
        assert r.frechet["b"] == pytest.approx(
            rollout_frechet(unicycle_rollout(times, V, 0.1), human)
        )
    assert results[0].horizon_s == pytest.approx(2.0)
    assert results[-5].horizon_s == pytest.approx(0.4)
    assert np.isnan(results[-1].frechet["a"])
    assert len(q) == 0
