"""Open-loop trajectory metrics: command errors against the human and rollout-vs-human Fréchet."""

# The human's "future path" at time t is where the recorded robot actually went over the planner's
# horizon, expressed in the robot frame at t (x forward, y left), sampled at the same times as the
# planner's rollout so both curves cover the same stretch of time.

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from vilam_viz.geometry import pose_xyyaw, to_robot_frame, to_world_frame
from vilam_viz.metrics.frechet import discrete_frechet, discrete_frechet_batch
from vilam_viz.types import Pose2D, Twist2D

__all__ = [
    "FutureFrechetQueue",
    "ScoredFrame",
    "command_error",
    "human_future_path",
    "interpolate_poses",
    "path_length",
    "rollout_frechet",
    "rollout_frechets",
    "to_robot_frame",
    "to_world_frame",
]

PoseLike = Pose2D | Sequence[float] | np.ndarray


def interpolate_poses(stamps_ns: np.ndarray, poses: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """Linear interpolation of (K, 3) poses at times `t_ns` (M,), yaw unwrapped; clamps at ends."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if len(stamps) != len(poses) or len(stamps) == 0:
        raise ValueError(
            f"need matching non-empty stamps and poses; got {len(stamps)} and {len(poses)}"
        )
    if np.any(np.diff(stamps) <= 0):
        raise ValueError("pose stamps must be strictly increasing")
    # relative float seconds keep full precision for ns stamps near 1.7e18
    ts = (stamps - stamps[0]).astype(np.float64)
    tq = (np.asarray(t_ns, dtype=np.int64) - stamps[0]).astype(np.float64)
    yaw = np.unwrap(poses[:, 2])
    return np.stack(
        [np.interp(tq, ts, poses[:, 0]), np.interp(tq, ts, poses[:, 1]), np.interp(tq, ts, yaw)],
        axis=-1,
    )


def human_future_path(
    stamps_ns: np.ndarray, poses: np.ndarray, t_ns: int, times_s: np.ndarray
) -> np.ndarray:
    """Where the recorded robot was at t + `times_s` (s, increasing), in the robot frame at t.

    Returns (M, 2) with M <= len(times_s): samples past the last recorded pose are cut (never
    extrapolated), so a frame near the end of a recording gets a shorter path.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    rel = np.asarray(times_s, dtype=np.float64).reshape(-1)
    q = int(t_ns) + np.round(rel * 1e9).astype(np.int64)
    q = q[q <= stamps[-1]]
    if len(q) == 0:
        interpolate_poses(stamps, poses, np.array([t_ns]))  # (its checks of the poses)
        return np.zeros((0, 2))
    # the robot's pose at t and at the future times in one pass (each sample on its own)
    at = interpolate_poses(stamps, poses, np.concatenate([np.array([t_ns], dtype=np.int64), q]))
    return to_robot_frame(at[1:, :2], at[0])


def rollout_frechet(rollout_xy: np.ndarray, human_xy: np.ndarray) -> float:
    """Fréchet distance between a rollout (T, 2+) and the human's path on the same time samples.

    When the human's path was cut by the end of the recording (M < T) the rollout is cut to the
    same M samples, so both cover the same time span. NaN when fewer than 2 samples remain.
    """
    r = np.asarray(rollout_xy, dtype=np.float64)[:, :2]
    h = np.asarray(human_xy, dtype=np.float64)[:, :2]
    m = min(len(r), len(h))
    if m < 2:
        return float("nan")
    return discrete_frechet(r[:m], h[:m])


def rollout_frechets(
    rollouts: Sequence[np.ndarray], human_xy: np.ndarray, compiled: bool = False
) -> list[float]:
    """`rollout_frechet` of each rollout (T_i, 2+) against one human path, those of one length
    scored in one batched DP (`discrete_frechet_batch`: the same bits as one at a time;
    `compiled`: numba's DP where installed, the same bits again)."""
    h = np.asarray(human_xy, dtype=np.float64)[:, :2]
    out = [float("nan")] * len(rollouts)
    by_len: dict[int, list[int]] = {}
    for i, r in enumerate(rollouts):
        m = min(len(r), len(h))
        if m >= 2:
            by_len.setdefault(m, []).append(i)
    for m, idx in by_len.items():
        curves = np.stack([np.asarray(rollouts[i], dtype=np.float64)[:m, :2] for i in idx])
        for i, d in zip(idx, discrete_frechet_batch(curves, h[:m], compiled), strict=True):
            out[i] = float(d)
    return out


def command_error(
    command: Twist2D | Sequence[float], human: Twist2D | Sequence[float]
) -> tuple[float, float]:
    """(|Δv|, |Δω|) between a method's command and the human's, in m/s and rad/s."""
    c = np.asarray(command, dtype=np.float64).reshape(2)
    h = np.asarray(human, dtype=np.float64).reshape(2)
    dv, dw = np.abs(c - h)
    return float(dv), float(dw)


def path_length(xy: np.ndarray) -> float:
    """Length of a polyline (K, 2+) in metres (0 for fewer than two points)."""
    p = np.asarray(xy, dtype=np.float64)[:, :2]
    if len(p) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


@dataclass(frozen=True)
class ScoredFrame:
    """Open-loop Fréchet of each method's chosen rollout at one frame."""

    frame: int
    stamp_ns: int
    frechet: dict[str, float]  # method -> distance in m (NaN when the horizon was too short)
    horizon_s: float  # the time span actually compared (shorter at the end of a recording)


@dataclass
class _Pending:
    frame: int
    stamp_ns: int
    rollouts: dict[str, np.ndarray]
    times_s: np.ndarray


@dataclass
class FutureFrechetQueue:
    """Scores rollouts against the human's future for a streaming replay, with bounded memory.

    The human's future at frame t is only known once the replay has read the poses up to
    t + horizon; this queue holds each frame's rollouts until then and keeps only the poses
    still needed. Push poses with `push_pose` (in time order), rollouts with `push_rollouts`,
    collect finished frames with `pop_ready()`, and at the end of the stream `flush()` scores
    the rest against whatever future was recorded.
    """

    _stamps: deque[int] = field(default_factory=deque)
    _poses: deque[tuple[float, float, float]] = field(default_factory=deque)
    _pending: deque[_Pending] = field(default_factory=deque)

    def push_pose(self, stamp_ns: int, pose: PoseLike) -> None:
        """Add the pose at `stamp_ns` (stamps must increase)."""
        if self._stamps and stamp_ns <= self._stamps[-1]:
            return  # duplicate or out-of-order odometry sample: keep the first
        self._stamps.append(int(stamp_ns))
        self._poses.append(pose_xyyaw(pose))

    def push_rollouts(
        self,
        frame: int,
        stamp_ns: int,
        rollouts: Mapping[str, np.ndarray],
        times_s: np.ndarray,
    ) -> None:
        """Queue each method's chosen rollout (T, 2+), sampled at `times_s` (T,) after stamp_ns."""
        self._pending.append(
            _Pending(
                frame,
                int(stamp_ns),
                {k: np.asarray(v, dtype=np.float64)[:, :2] for k, v in rollouts.items()},
                np.asarray(times_s, dtype=np.float64).reshape(-1),
            )
        )

    def _score(self, item: _Pending) -> ScoredFrame:
        stamps = np.fromiter(self._stamps, dtype=np.int64, count=len(self._stamps))
        poses = np.array(self._poses, dtype=np.float64).reshape(-1, 3)
        if len(stamps) == 0 or item.stamp_ns < stamps[0]:
            nan = {k: float("nan") for k in item.rollouts}
            return ScoredFrame(item.frame, item.stamp_ns, nan, 0.0)
        human = human_future_path(stamps, poses, item.stamp_ns, item.times_s)
        span = float(item.times_s[len(human) - 1]) if len(human) else 0.0
        scores = {k: rollout_frechet(r, human) for k, r in item.rollouts.items()}
        return ScoredFrame(item.frame, item.stamp_ns, scores, span)

    def _trim(self) -> None:
        keep_from = (
            self._pending[0].stamp_ns
            if self._pending
            else (self._stamps[-1] if self._stamps else 0)
        )
        # keep one pose at or before the oldest pending stamp so it can still be interpolated
        while len(self._stamps) >= 2 and self._stamps[1] <= keep_from:
            self._stamps.popleft()
            self._poses.popleft()

    def pop_ready(self) -> list[ScoredFrame]:
        """Frames whose whole horizon is now covered by recorded poses, oldest first."""
        out: list[ScoredFrame] = []
        while self._pending and self._stamps:
            item = self._pending[0]
            end = (
                item.stamp_ns + round(float(item.times_s[-1]) * 1e9)
                if len(item.times_s)
                else item.stamp_ns
            )
            if self._stamps[-1] < end:
                break
            out.append(self._score(self._pending.popleft()))
        self._trim()
        return out

    def flush(self) -> list[ScoredFrame]:
        """Score every frame still waiting, against the (shorter) future that was recorded."""
        out = self.pop_ready()
        while self._pending:
            out.append(self._score(self._pending.popleft()))
        self._trim()
        return out

    def __len__(self) -> int:
        return len(self._pending)
