"""Closed-loop episode metrics (success, time to goal, Fréchet to the expert, proxemics, jerk) and
their average over trials."""

# Closed-loop episode metrics (success, time to goal, Fréchet to the expert, proxemics, jerk) and
# their average over trials the way the paper's table averages them.
#
# The paper defines time to goal over successful trials (Sec. "Evaluation Metrics") but its table
# caption says every metric is averaged over successful and unsuccessful trials alike. We follow the
# caption by default: a failed trial contributes the time until it ended (collision, freezing or
# time limit), which is why a method that crashes early can show a short time to goal, as DWA does
# in the paper's scenarios 2-4. `failed_time` switches to a time-limit penalty or to successful
# trials only, and the aggregate always also reports the successful-trials-only mean.

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from vilam_viz.geometry import to_robot_frames
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.metrics.config import EpisodeMetricsConfig
from vilam_viz.metrics.frechet import discrete_frechet
from vilam_viz.metrics.trajectory import path_length

__all__ = [
    "COLLISION_KINDS",
    "EpisodeMetrics",
    "EpisodeTrace",
    "Outcome",
    "aggregate_episodes",
    "episode_metrics",
    "person_clearance",
    "resample_polyline",
    "time_to_goal_samples",
]

Outcome = Literal["success", "collision", "frozen", "timeout"]
COLLISION_KINDS = ("person", "obstacle", "curb")


@dataclass(frozen=True)
class EpisodeTrace:
    """What happened in one closed-loop episode, one row per simulator step.

    `people` is (K, P, 3) holding x, y, radius per person, NaN rows where a person is absent;
    `collisions` holds the simulator's collision kind at each step (None when clear);
    `reached_goal` is the simulator's own verdict when it has one (else the goal tolerance decides).
    """

    times_s: np.ndarray  # (K,) seconds since the episode start, increasing
    poses: np.ndarray  # (K, 3) x, y, yaw in the world frame
    goal_xy: tuple[float, float]
    twists: np.ndarray | None = None  # (K, 2) executed v, w
    people: np.ndarray | None = None  # (K, P, 3)
    collisions: Sequence[str | None] | None = None  # (K,)
    time_limit_s: float | None = None
    reached_goal: bool | None = None

    @classmethod
    def from_ground_truth(
        cls,
        records: Sequence[GroundTruth],
        *,
        time_limit_s: float | None = None,
        reached_goal: bool | None = None,
        goal_xy: tuple[float, float] | None = None,
    ) -> EpisodeTrace:
        """Build a trace from the simulator's per-step ground truth (robot, people, collisions)."""
        if not records:
            raise ValueError("an episode needs at least one ground-truth record")
        t0 = records[0].stamp_ns
        times = np.array([(r.stamp_ns - t0) * 1e-9 for r in records])
        poses = np.array([r.robot for r in records], dtype=np.float64)
        twists = np.array([r.robot_twist for r in records], dtype=np.float64)
        n_people = max(len(r.people) for r in records)
        people = np.full((len(records), n_people, 3), np.nan)
        for k, r in enumerate(records):  # once per episode step, not on a hot path
            for p_i, p in enumerate(r.people):
                people[k, p_i] = (p.x, p.y, p.radius)
        goal = goal_xy or next((r.goal for r in records if r.goal is not None), None)
        if goal is None:
            raise ValueError("no goal in the ground-truth records; pass goal_xy")
        return cls(
            times_s=times,
            poses=poses,
            goal_xy=(float(goal[0]), float(goal[1])),
            twists=twists,
            people=people,
            collisions=[r.collision for r in records],
            time_limit_s=time_limit_s,
            reached_goal=reached_goal,
        )


@dataclass(frozen=True)
class EpisodeMetrics:
    """One episode's figures; `to_dict`/`from_dict` round-trip through JSON (episodes.jsonl)."""

    outcome: Outcome
    success: bool
    time_to_goal_s: float | None  # only for successful episodes
    duration_s: float  # until the episode ended (goal, first collision, or end of trace)
    frechet_to_expert: float | None  # None without an expert path
    collisions: dict[str, int] = field(default_factory=dict)  # collision onsets by kind
    first_collision: str | None = None
    path_length: float = 0.0
    min_person_distance: float | None = None  # None when no person was present
    time_in_personal_s: float = 0.0
    time_in_intimate_s: float = 0.0
    jerk_linear: float = 0.0  # mean |d²v/dt²|, m/s³
    jerk_angular: float = 0.0  # mean |d²ω/dt²|, rad/s³
    n_steps: int = 0
    time_limit_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The metrics by name (an episode record's fields)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> EpisodeMetrics:
        """The metrics from a record's fields (unknown keys ignored)."""
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


def resample_polyline(xy: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` metres of arc length along a polyline, endpoints kept (step 0: as is)."""
    p = np.asarray(xy, dtype=np.float64)[:, :2]
    if step <= 0 or len(p) < 2:
        return p
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    if s[-1] == 0.0:
        return p[:1]
    q = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])], axis=-1)


def person_clearance(
    poses: np.ndarray, people: np.ndarray, cfg: EpisodeMetricsConfig
) -> np.ndarray:
    """(K,) distance from the robot to the nearest person at each step (inf when nobody is there).

    'clearance' is the signed distance from the rectangular footprint to the person's circle
    (negative when overlapping); 'centre' is between the robot origin and the person's centre.
    """
    poses = np.asarray(poses, dtype=np.float64)
    people = np.asarray(people, dtype=np.float64)
    if people.size == 0:
        return np.full(len(poses), np.inf)
    d = people[..., :2] - poses[:, None, :2]  # (K, P, 2)
    if cfg.person_distance == "centre":
        dist = np.linalg.norm(d, axis=-1)
    else:
        local = to_robot_frames(people[..., :2], poses)  # (K, P, 2) in each pose's frame
        q = np.abs(local) - (0.5 * cfg.robot_length, 0.5 * cfg.robot_width)
        outside = np.linalg.norm(np.clip(q, 0.0, None), axis=-1)
        inside = np.minimum(np.max(q, axis=-1), 0.0)
        dist = outside + inside - np.nan_to_num(people[..., 2], nan=0.0)
    dist = np.where(np.isnan(people[..., 0]), np.inf, dist)
    return np.min(dist, axis=1)


def _jerk(values: np.ndarray, times: np.ndarray) -> float:
    if len(values) < 3:
        return 0.0
    # second-order edges: exact for a quadratic v(t), so constant jerk is recovered exactly
    acc = np.gradient(values, times, edge_order=2)
    return float(np.mean(np.abs(np.gradient(acc, times, edge_order=2))))


def _velocities_from_poses(poses: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward speed (displacement along the heading) and yaw rate by finite differences."""
    if len(t) < 2:
        return np.zeros(len(t)), np.zeros(len(t))
    vx = np.gradient(poses[:, 0], t)
    vy = np.gradient(poses[:, 1], t)
    v = vx * np.cos(poses[:, 2]) + vy * np.sin(poses[:, 2])
    return v, np.gradient(np.unwrap(poses[:, 2]), t)


def _collision_onsets(kinds: Sequence[str | None]) -> dict[str, int]:
    out: dict[str, int] = {}
    prev: str | None = None
    for k in kinds:  # per step, once per episode
        if k is not None and k != prev:
            out[k] = out.get(k, 0) + 1
        prev = k
    return out


def episode_metrics(
    trace: EpisodeTrace,
    expert_xy: np.ndarray | None = None,
    cfg: EpisodeMetricsConfig | None = None,
) -> EpisodeMetrics:
    """Judge one episode: the first of goal reached / first collision ends it.

    Success = goal reached with no collision before it. A failed episode is 'collision', else
    'frozen' when its last `freeze_window_s` moved less than `freeze_distance`, else 'timeout'.
    Path-based figures use the trace up to the end; collisions are counted over the whole trace.
    """
    cfg = cfg or EpisodeMetricsConfig()
    t = np.asarray(trace.times_s, dtype=np.float64)
    poses = np.asarray(trace.poses, dtype=np.float64).reshape(-1, 3)
    k_total = len(t)
    if k_total == 0 or len(poses) != k_total:
        raise ValueError(
            f"trace needs matching non-empty times and poses; got {k_total} and {len(poses)}"
        )
    kinds = list(trace.collisions) if trace.collisions is not None else [None] * k_total
    col_idx = next((i for i, k in enumerate(kinds) if k is not None), None)
    outcome, end = _outcome(trace, t, poses, col_idx, cfg)
    sl = slice(0, end + 1)
    tt, pp = t[sl], poses[sl]
    duration = float(tt[-1] - t[0])
    frechet = None
    if expert_xy is not None and len(expert_xy):
        frechet = discrete_frechet(
            resample_polyline(pp[:, :2], cfg.frechet_resample),
            resample_polyline(np.asarray(expert_xy)[:, :2], cfg.frechet_resample),
        )
    min_person, personal, intimate = _person_exposure(trace, sl, tt, pp, cfg)
    if trace.twists is not None:
        tw = np.asarray(trace.twists, dtype=np.float64)[sl]
        v, w = tw[:, 0], tw[:, 1]
    else:
        v, w = _velocities_from_poses(pp, tt)

    return EpisodeMetrics(
        outcome=outcome,
        success=outcome == "success",
        time_to_goal_s=duration if outcome == "success" else None,
        duration_s=duration,
        frechet_to_expert=frechet,
        collisions=_collision_onsets(kinds),
        first_collision=kinds[col_idx] if col_idx is not None else None,
        path_length=path_length(pp),
        min_person_distance=min_person,
        time_in_personal_s=personal,
        time_in_intimate_s=intimate,
        jerk_linear=_jerk(v, tt),
        jerk_angular=_jerk(w, tt),
        n_steps=end + 1,
        time_limit_s=trace.time_limit_s,
    )


def _outcome(
    trace: EpisodeTrace,
    t: np.ndarray,
    poses: np.ndarray,
    col_idx: int | None,
    cfg: EpisodeMetricsConfig,
) -> tuple[Outcome, int]:
    """The episode's outcome and the index of its last step: the first collision unless the
    goal came first (within `goal_tolerance`, or as the trace says), else frozen or timeout."""
    k_total = len(t)
    goal_dist = np.linalg.norm(poses[:, :2] - np.asarray(trace.goal_xy, dtype=np.float64), axis=1)
    at_goal = np.flatnonzero(goal_dist <= cfg.goal_tolerance)
    goal_idx = int(at_goal[0]) if len(at_goal) else None
    if trace.reached_goal is True and goal_idx is None:
        goal_idx = k_total - 1
    if trace.reached_goal is False:
        goal_idx = None
    if col_idx is not None and (goal_idx is None or col_idx <= goal_idx):
        return "collision", col_idx
    if goal_idx is not None:
        return "success", goal_idx
    end = k_total - 1
    recent = t >= t[end] - cfg.freeze_window_s
    moved = np.max(np.linalg.norm(poses[recent, :2] - poses[end, :2], axis=1))
    long_enough = t[end] - t[0] >= cfg.freeze_window_s
    return ("frozen" if long_enough and moved < cfg.freeze_distance else "timeout"), end


def _person_exposure(
    trace: EpisodeTrace, sl: slice, tt: np.ndarray, pp: np.ndarray, cfg: EpisodeMetricsConfig
) -> tuple[float | None, float, float]:
    """(closest clearance to a person or None, seconds within personal space, seconds within
    intimate space) over the episode's steps `sl`; each step's state holds until the next."""
    min_person: float | None = None
    personal = intimate = 0.0
    if trace.people is not None and np.asarray(trace.people).size:
        clearance = person_clearance(pp, np.asarray(trace.people)[sl], cfg)
        if np.isfinite(clearance).any():
            min_person = float(np.min(clearance))
        dt = np.append(np.diff(tt), 0.0)  # each step's state holds until the next step
        personal = float(np.sum(dt[clearance < cfg.personal_space]))
        intimate = float(np.sum(dt[clearance < cfg.intimate_space]))
    return min_person, personal, intimate


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def time_to_goal_samples(
    episodes: Sequence[EpisodeMetrics],
    *,
    failed_time: Literal["duration", "time_limit", "exclude"] = "duration",
) -> list[float | None]:
    """Each trial's contribution to the table's time to goal under `failed_time` (see the module
    docstring): the values `aggregate_episodes` averages, and the sample its interval resamples."""
    if failed_time == "duration":
        return [e.duration_s for e in episodes]
    if failed_time == "time_limit":
        if any(not e.success and e.time_limit_s is None for e in episodes):
            raise ValueError("failed_time='time_limit' needs every failed episode's time_limit_s")
        return [e.duration_s if e.success else e.time_limit_s for e in episodes]
    return [e.time_to_goal_s for e in episodes if e.success]


def aggregate_episodes(
    episodes: Sequence[EpisodeMetrics],
    *,
    failed_time: Literal["duration", "time_limit", "exclude"] = "duration",
) -> dict[str, Any]:
    """Average a method's trials on one scenario the way the paper's table does (all trials).

    `success_rate` is in percent. `time_to_goal_s` follows `failed_time` (see the module
    docstring); `time_to_goal_successful_s` is always the successful-trials-only mean. None marks
    a figure with no trial to average.
    """
    if not episodes:
        raise ValueError("no episodes to aggregate")
    ttg = _mean(time_to_goal_samples(episodes, failed_time=failed_time))
    collisions: dict[str, int] = dict.fromkeys(COLLISION_KINDS, 0)
    outcomes: dict[str, int] = dict.fromkeys(("success", "collision", "frozen", "timeout"), 0)
    for e in episodes:
        outcomes[e.outcome] += 1
        for k, n in e.collisions.items():
            collisions[k] = collisions.get(k, 0) + n
    people = [e.min_person_distance for e in episodes if e.min_person_distance is not None]
    return {
        "n_trials": len(episodes),
        "success_rate": 100.0 * sum(e.success for e in episodes) / len(episodes),
        "time_to_goal_s": ttg,
        "time_to_goal_successful_s": _mean([e.time_to_goal_s for e in episodes if e.success]),
        "failed_time": failed_time,
        "frechet": _mean([e.frechet_to_expert for e in episodes]),
        "path_length": _mean([e.path_length for e in episodes]),
        "min_person_distance": _mean(people),
        "min_person_distance_worst": float(min(people)) if people else None,
        "time_in_personal_s": _mean([e.time_in_personal_s for e in episodes]),
        "time_in_intimate_s": _mean([e.time_in_intimate_s for e in episodes]),
        "jerk_linear": _mean([e.jerk_linear for e in episodes]),
        "jerk_angular": _mean([e.jerk_angular for e in episodes]),
        "collisions": collisions,
        "outcomes": outcomes,
    }
