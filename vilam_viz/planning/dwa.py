"""The socially aware Dynamic Window Approach: every candidate as arrays, every term kept."""

# Fox, Burgard and Thrun (1997) with the ViLAM social term: J(v, ω) = Σ β·cost over the registered
# cost terms with a non-zero weight (`terms.py`), minimised over V_r, the dynamic window minus
# candidates whose footprint meets a LiDAR point, or that could not stop before doing so. soc(v, ω)
# reads the attention map at each path's poses projected into the image through the ground
# homography and reduces them per `social.reduce`: the maximum along the rollout in the paper's
# preset (`social_paper`); the `social` preset takes the mean along each candidate's arc out to
# 4 m (`lookahead_m`), read through a ground memory of the map fading with a 2 s time constant
# (`memory_s`).
# A plan is the steps of `DwaPlanner.plan`: check the inputs, the candidate grid, V_r, the pixels,
# the cost terms, J, the choice. Returns a `PlanResult`; logs nothing.

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from vilam_viz.camera import CameraModel
from vilam_viz.errors import PlanningError
from vilam_viz.geometry import to_robot_frame
from vilam_viz.planning.clearance import (
    BodyOutline,
    footprint_clearance,
    footprint_clearance_min,
)
from vilam_viz.planning.collision import (
    DistanceGrid,
    Footprint,
    OffsetTable,
    first_hits,
    grid_box,
)
from vilam_viz.planning.config import PlannerConfig
from vilam_viz.planning.costs import SharedWeights, project_rollouts
from vilam_viz.planning.memory import GroundMemory
from vilam_viz.planning.rollout import rollout_grid, rollout_times, rollout_trig, rollout_xy
from vilam_viz.planning.terms import COST_TERMS, TermInputs
from vilam_viz.planning.window import dynamic_window, grid_samples, window_axes
from vilam_viz.types import LaserScan2D, Twist2D

_Lidar = tuple[np.ndarray, np.ndarray, np.ndarray | None]  # first hits, clearance, per pose
_VelocityKey = tuple[float, float, float, float]  # v, ω and their signs (-0.0 apart from 0.0)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PlanResult:
    """One planning step: all candidates with their rollouts, pixels, costs and the choice.

    Arrays are read-only. Index i runs over candidates in `samples` order (v-major grid).
    """

    method: str
    samples: np.ndarray  # (N, 2) candidate (v, ω)
    times: np.ndarray  # (T,) rollout times, s
    trajectories: np.ndarray  # (N, T, 3) robot-frame x, y, yaw at the planning instant
    pixels: np.ndarray  # (N, T, 2) image pixels (u, v); NaN behind the camera or without camera
    pixels_valid: np.ndarray  # (N, T) in front of the camera and inside the image
    pixels_in_front: np.ndarray  # (N, T) in front of the camera (outside the image possible)
    costs: dict[str, np.ndarray]  # name -> (N,): every term of `terms` and its parts (goal,
    #   goal_distance, goal_heading, clearance, velocity, and soc when a map was given)
    weights: dict[str, float]  # the β of every term in `total`
    total: np.ndarray  # (N,) J = Σ β·cost (also for inadmissible candidates)
    admissible: np.ndarray  # (N,) bool, the set V_r
    hit_step: np.ndarray  # (N,) int, first rollout pose touching a LiDAR point, -1 for none
    clearance_m: np.ndarray  # (N,) clearance.measure=footprint: nearest LiDAR point to the
    #   robot's rectangle along the path, capped at clearance.inflation_radius_m; centre: to the
    #   path's centre line, capped at clearance_cap_m (the cap also without a scan), m
    chosen: int  # index of the chosen candidate, -1 when none is admissible
    command: Twist2D  # the chosen (v, ω), or a stop within the deceleration limits
    reason: str  # why no candidate was admissible; "" when one was chosen
    window: tuple[float, float, float, float]  # (v_lo, v_hi, w_lo, w_hi)
    plan_time_s: float = field(default=0.0)
    terms: tuple[str, ...] = ()  # the cost terms computed (`terms.COST_TERMS` order); the other
    #                              keys of `costs` are their parts (goal_distance, goal_heading)

    @property
    def ok(self) -> bool:
        """Whether an admissible candidate was chosen."""
        return self.chosen >= 0

    @property
    def chosen_trajectory(self) -> np.ndarray | None:
        """(T, 3) rollout of the chosen candidate, or None."""
        return self.trajectories[self.chosen] if self.ok else None


def scan_points(scan: LaserScan2D | npt.ArrayLike | None) -> np.ndarray:
    """(M, 2) robot-frame points from a scan (whose frame is the robot's) or an (M, 2) array."""
    if scan is None:
        return np.zeros((0, 2))
    if isinstance(scan, LaserScan2D):
        return scan.points()  # finite returns within the scan's range limits
    pts = np.asarray(scan, dtype=np.float64)
    if pts.size == 0:
        return np.zeros((0, 2))
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise PlanningError(f"scan points must have shape (M, 2), got {pts.shape}")
    finite = np.isfinite(pts)
    if finite.all():  # the usual case: the points as given (the planner only reads them)
        return pts
    return pts[finite[:, 0] & finite[:, 1]]


def goal_in_robot_frame(goal_xy: Sequence[float] | np.ndarray, pose: Sequence[float]) -> np.ndarray:
    """A world/odometry-frame goal (x, y) as seen from the robot at `pose` (x, y, yaw): (2,)."""
    return to_robot_frame([float(goal_xy[0]), float(goal_xy[1])], pose)


def braking_stop(current: Twist2D, cfg: PlannerConfig) -> Twist2D:
    """The command that slows toward (0, 0) as fast as the limits allow in one period."""
    dv = cfg.robot.a_max * cfg.control_period_s
    dw = cfg.robot.alpha_max * cfg.control_period_s
    v, w = float(current.v), float(current.w)
    return Twist2D(
        float(np.sign(v) * max(abs(v) - dv, 0.0)), float(np.sign(w) * max(abs(w) - dw, 0.0))
    )


_Pixels = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # u, v, in_front, in_image


@dataclass
class _Candidates:
    """The candidate grid of one current velocity: window, axes, samples and rollouts."""

    key: _VelocityKey  # the current velocity
    window: tuple[float, float, float, float]
    v_axis: np.ndarray
    w_axis: np.ndarray
    samples: np.ndarray  # (N, 2)
    xyz: np.ndarray  # (3, N, T)
    trajectories: np.ndarray  # (N, T, 3) view of xyz
    cos_yaw: np.ndarray | None = None
    sin_yaw: np.ndarray | None = None
    _views: dict[bytes, tuple[np.ndarray, ...]] = field(default_factory=dict)
    _extent: tuple[np.ndarray, np.ndarray] | None = None
    _centre: tuple[object, np.ndarray, np.ndarray] | None = None
    _arcs: dict[tuple[object, ...], tuple[np.ndarray, np.ndarray, np.ndarray, _Pixels]] = field(
        default_factory=dict
    )
    # the social term's bilinear weights along these rollouts (every planner of the grid's)
    weights: SharedWeights = field(default_factory=SharedWeights)
    # A grid can be shared by planners on several threads (`RolloutCache`). What it keeps is
    # deterministic and read-only, so two threads computing the same entry store equal values;
    # a look-up is one dict `get` or attribute read, and every insert and eviction of the small
    # per-camera tables (and the trigonometry's fill) holds this lock.
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def lookahead(
        self, lookahead_m: float, horizon_s: float, times: np.ndarray, camera: CameraModel
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, _Pixels]:
        """Each candidate's arc (same curvature) stretched to at least `lookahead_m`: (N, T)
        x, y, the (N,) stretched speeds and the arc's u, v, in_front, in_image in `camera`'s
        image (read-only; kept per look-ahead and camera)."""
        key = (lookahead_m, horizon_s, camera.cache_key)
        hit = self._arcs.get(key)
        if hit is None:
            speeds = self.samples[:, 0]
            grow = np.maximum(lookahead_m / np.maximum(np.abs(speeds) * horizon_s, 1e-9), 1.0)
            grow = np.where(speeds == 0.0, 1.0, grow)  # turning on the spot: no path to extend
            lx, ly = rollout_xy(self.samples * grow[:, None], times)
            pu, pv, front, inside = project_rollouts(lx, ly, camera)
            look = (_frozen(pu), _frozen(pv), _frozen(front), _frozen(inside))
            hit = (_frozen(lx), _frozen(ly), _frozen(speeds * grow), look)
            with self._lock:
                if len(self._arcs) >= 2:
                    self._arcs.pop(next(iter(self._arcs)), None)
                self._arcs[key] = hit
        return hit

    def centre_cells(self, grid: DistanceGrid) -> tuple[np.ndarray, np.ndarray]:
        """`grid.cells` of the rollout poses (flat), kept for the last grid box: a repeated
        velocity builds its grid over the same box, so only the distances are read anew."""
        key = grid.box_key
        if self._centre is None or self._centre[0] != key:
            flat, slack = grid.cells(self.xyz[0].ravel(), self.xyz[1].ravel())
            self._centre = (key, _frozen(flat), _frozen(slack))
        return self._centre[1], self._centre[2]

    def box(self, pad: float) -> tuple[np.ndarray, np.ndarray]:
        """`grid_box` of the rollouts widened by `pad` (their extent kept)."""
        if self._extent is None:
            self._extent = grid_box(self.xyz[0], self.xyz[1], 0.0)
        lo, hi = self._extent
        return lo - pad, hi + pad

    def projected(self, camera: CameraModel) -> tuple[np.ndarray, ...]:
        """Read-only u, v, in_front, in_image (N, T) and pixels (N, T, 2; NaN behind the
        camera) of the rollouts in `camera`'s image, kept per camera."""
        key = camera.cache_key
        hit = self._views.get(key)
        if hit is None:
            u, v, in_front, in_image = project_rollouts(self.xyz[0], self.xyz[1], camera)
            # (N, T, 2) as a view of two contiguous planes: stacking on the last axis directly,
            # or a broadcast np.where there, costs several times more.
            nan = np.nan
            pixels = np.stack([np.where(in_front, u, nan), np.where(in_front, v, nan)]).transpose(
                1, 2, 0
            )
            hit = tuple(_frozen(a) for a in (u, v, in_front, in_image, pixels))
            with self._lock:
                if len(self._views) >= 2:
                    self._views.pop(next(iter(self._views)), None)
                self._views[key] = hit
        return hit

    def add_trig(self, times: np.ndarray) -> None:
        """Add the rollouts' cos/sin of yaw (read-only) if not there yet."""
        if self.cos_yaw is not None:
            return
        cos_yaw, sin_yaw = rollout_trig(self.v_axis, self.w_axis, times)
        with self._lock:
            # sine first: a planner sharing the grid reads both once it sees the cosine
            if self.cos_yaw is None:
                self.sin_yaw, self.cos_yaw = _frozen(sin_yaw), _frozen(cos_yaw)


class RolloutCache:
    """The candidate grids (window, samples, rollouts, their pixels) and their LiDAR results
    (first hits, clearance), shared by the planners a driver hands it to.

    Planners of one robot geometry on one frame (a replay's methods) plan from one velocity and
    one scan: the first builds, the others reuse. Keys hold everything a result depends on (the
    planner's geometry signature, the velocity, the scan's bytes) and results are deterministic
    and read-only, so a reuse returns exactly what a fresh computation would. Keeps the last
    `grids` grids and `lidar` LiDAR results; safe under threads (every read and write of its
    tables holds its lock). Planners without a cache compute their own.
    """

    def __init__(self, grids: int = 16, lidar: int = 8) -> None:
        self._lock = threading.Lock()
        self._keep_grids, self._keep_lidar = grids, lidar
        self._grids: dict[tuple[str, _VelocityKey], _Candidates] = {}
        self._lidar: dict[tuple[object, ...], _Lidar] = {}

    def grid(self, key: tuple[str, _VelocityKey]) -> _Candidates | None:
        """The kept grid of (geometry signature, velocity), or None."""
        with self._lock:
            return self._grids.get(key)

    def keep_grid(self, key: tuple[str, _VelocityKey], grid: _Candidates) -> _Candidates:
        """Keep `grid` (the oldest goes beyond the limit); returns the one kept for `key`
        (another thread's, when it kept one first)."""
        with self._lock:
            kept = self._grids.get(key)
            if kept is not None:
                return kept
            if len(self._grids) >= self._keep_grids:
                self._grids.pop(next(iter(self._grids)), None)
            self._grids[key] = grid
            return grid

    def lidar(self, key: tuple[object, ...]) -> _Lidar | None:
        """The kept LiDAR results of (geometry signature, velocity, scan), or None."""
        with self._lock:
            return self._lidar.get(key)

    def keep_lidar(self, key: tuple[object, ...], result: _Lidar) -> None:
        """Keep `result` (the oldest goes beyond the limit)."""
        with self._lock:
            if key not in self._lidar and len(self._lidar) >= self._keep_lidar:
                self._lidar.pop(next(iter(self._lidar)), None)
            self._lidar[key] = result


@dataclass(frozen=True)
class _Admissible:
    """The LiDAR and braking tests of one step's candidates (read-only)."""

    clearance: np.ndarray  # (N,) m
    pose_clearance: np.ndarray | None  # (N, T) for clearance.reduce=mean
    collides: np.ndarray  # (N,) a hit within the collision horizon
    can_stop: np.ndarray  # (N,) room to brake before the first hit
    admissible: np.ndarray  # (N,) the set V_r
    hit_step: np.ndarray  # (N,) first hit pose, -1 for none
    zero: np.ndarray  # (N,) zeros


class DwaPlanner:
    """Vectorised DWA over a (v, ω) grid; configured once, called once per frame with `plan`."""

    def __init__(
        self, config: PlannerConfig | None = None, *, cache: RolloutCache | None = None
    ) -> None:
        self.config = config or PlannerConfig()
        self.footprint = Footprint.from_robot(self.config.robot, self.config.footprint_margin_m)
        self.body = Footprint.from_robot(self.config.robot, 0.0)  # clearance is from the body
        self._offsets = OffsetTable()  # the few-point distance grids' stamp table, grown once
        self._outline = BodyOutline.of(self.body, self.config.grid_resolution_m)
        tau = self.config.social.memory_s
        self.memory = GroundMemory(tau) if tau is not None else None
        self.times = _frozen(rollout_times(self.config.horizon_s, self.config.steps))
        r = self.config.robot
        self._reach_m = max(r.v_max, -r.v_min) * self.config.horizon_s
        h = self.config.collision_horizon_s
        self._collision_steps = (
            self.config.steps if h is None else int(np.sum(self.times <= h + 1e-9))
        )
        # Per-config values a step would otherwise recompute (the config is fixed once built).
        cfg = self.config
        self._weights = cfg.weights.active()
        unknown = [k for k in self._weights if k not in COST_TERMS]
        if unknown:
            raise PlanningError(
                f"planner {cfg.name!r}: weights {', '.join(unknown)} name no cost term; registered: "
                + ", ".join(COST_TERMS.names())
            )
        self._weighted = [t for t in COST_TERMS.terms() if t.name in self._weights]
        self._by_footprint = cfg.clearance.measure == "footprint"
        self._clearance_reach = (
            cfg.clearance.inflation_radius_m if self._by_footprint else cfg.clearance_cap_m
        )
        res = cfg.grid_resolution_m
        pad = max(self.footprint.extent + 2.0 * res * np.sqrt(2.0), cfg.clearance_cap_m)
        if self._by_footprint:  # every return within `reach` of the body must be in the grid
            pad = max(
                pad, self.body.half_diagonal + self._clearance_reach + 2.0 * res * np.sqrt(2.0)
            )
        self._grid_pad = pad + res
        # time of the last free pose by first-hit index 0..T (0 for a hit at the first pose)
        self._t_free = np.concatenate([[0.0], self.times])
        self._brake = (2.0 * r.a_max, 2.0 * r.alpha_max)
        self._blank: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._nothing: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}
        self._grids: dict[_VelocityKey, _Candidates] = {}
        # the candidate grids and LiDAR results shared with the other planners of the driver
        # that made the cache (None: this planner computes its own; benchmarks time the work)
        self.cache = cache
        # what the candidate grid depends on besides the velocity
        self._grid_sig = cfg.model_dump_json(
            include={"robot", "control_period_s", "v_samples", "w_samples", "horizon_s", "steps"}
        )
        # what the candidates' rollouts and LiDAR results depend on besides velocity and scan
        self._lidar_sig = cfg.model_dump_json(
            include={
                "robot",
                "control_period_s",
                "v_samples",
                "w_samples",
                "horizon_s",
                "steps",
                "footprint_margin_m",
                "grid_resolution_m",
                "clearance_cap_m",
                "clearance",
            }
        )

    def reset(self) -> None:
        """Forget the ground memory of the map (call at the start of each episode or recording)."""
        if self.memory is not None:
            self.memory.reset()

    def plan(
        self,
        goal: npt.ArrayLike,
        velocity: Twist2D,
        *,
        attention: npt.ArrayLike | None = None,
        camera: CameraModel | None = None,
        scan: LaserScan2D | npt.ArrayLike | None = None,
        elapsed_s: float | None = None,
    ) -> PlanResult:
        """Choose (v, ω) toward `goal` (robot frame, m) from the current `velocity`.

        `attention` is an h×w map in [0, 1] at any resolution of `camera`'s image; `scan` gives
        obstacles (a LaserScan2D in the robot frame, or (M, 2) points). Raises PlanningError for
        inputs the configured weights cannot use (e.g. a soc weight without a map or camera).
        `elapsed_s`: the time since the previous plan, which moves the ground memory of the map
        (default `control_period_s`, right when plans come at that period).
        """
        t0 = time.perf_counter()
        goal_xy, current = self._check_inputs(goal, velocity, attention, camera)
        points = scan_points(scan)
        grid_of = self._candidates(current, trig=len(points) > 0)
        free = self._admissible(grid_of, points)
        look, pixels = self._pixels(grid_of, camera)
        inputs = self._term_inputs(
            grid_of, goal_xy, current, points, free, look, attention, camera, elapsed_s
        )
        costs, terms = self._costs(inputs)
        total = self._total(costs, len(grid_of.samples))
        chosen, command, reason = self._choose(current, points, free, total, grid_of.samples)
        for a in costs.values():
            a.setflags(write=False)
        return PlanResult(
            method=self.config.name,
            samples=grid_of.samples,
            times=self.times,
            trajectories=grid_of.trajectories,
            pixels=pixels,
            pixels_valid=look[3],
            pixels_in_front=look[2],
            costs=costs,
            weights=dict(self._weights),
            total=_frozen(total),
            admissible=_frozen(free.admissible),
            hit_step=free.hit_step,
            clearance_m=_frozen(free.clearance),
            chosen=chosen,
            command=command,
            reason=reason,
            window=grid_of.window,
            plan_time_s=time.perf_counter() - t0,
            terms=terms,
        )

    def _check_inputs(
        self,
        goal: npt.ArrayLike,
        velocity: Twist2D,
        attention: npt.ArrayLike | None,
        camera: CameraModel | None,
    ) -> tuple[np.ndarray, Twist2D]:
        """The goal as a finite (2,) array and the current velocity, or a PlanningError for
        inputs the weighted terms cannot use."""
        cfg = self.config
        goal_xy = np.asarray(goal, dtype=np.float64).reshape(-1)
        if goal_xy.shape != (2,) or not (math.isfinite(goal_xy[0]) and math.isfinite(goal_xy[1])):
            raise PlanningError(f"goal must be a finite robot-frame (x, y), got {goal!r}")
        given = {"attention": attention, "camera": camera}
        for term in self._weighted:
            missing = term.missing(given)
            if missing is not None:
                raise PlanningError(
                    f"planner {cfg.name!r} weights {term.name} but no {missing} was given"
                )
        current = Twist2D(float(velocity.v), float(velocity.w))
        if not (math.isfinite(current.v) and math.isfinite(current.w)):
            raise PlanningError(f"current velocity must be finite, got {velocity!r}")
        if attention is not None and camera is None:
            raise PlanningError("an attention map needs a camera model to be looked up")
        return goal_xy, current

    def _admissible(self, grid_of: _Candidates, points: np.ndarray) -> _Admissible:
        """V_r: the LiDAR footprint test and the classical braking test of every candidate."""
        n, t = grid_of.xyz[0].shape
        if not len(points):  # nothing to meet: every candidate is free and can stop (shared)
            hit, clearance, collides, can_stop, hit_step, zero = self._free(n, t)
            return _Admissible(clearance, None, collides, can_stop, can_stop, hit_step, zero)
        speed, turn = grid_of.samples[:, 0], grid_of.samples[:, 1]
        hit, clearance, pose_clearance = self._lidar(grid_of, points)
        collides = hit < self._collision_steps
        # Room to brake: arc length and turn to the last pose before the hit (t = 0 for the
        # first); no hit: room without end.
        t_free = self._t_free[hit]
        no_hit = hit >= t
        s_free = np.where(no_hit, np.inf, np.abs(speed) * t_free)
        a_free = np.where(no_hit, np.inf, np.abs(turn) * t_free)
        can_stop = (speed**2 <= self._brake[0] * s_free) & (turn**2 <= self._brake[1] * a_free)
        hit_step = _frozen(np.where(hit < t, hit, -1))
        zero = self._free(n, t)[5]
        return _Admissible(
            clearance, pose_clearance, collides, can_stop, ~collides & can_stop, hit_step, zero
        )

    def _pixels(
        self, grid_of: _Candidates, camera: CameraModel | None
    ) -> tuple[_Pixels, np.ndarray]:
        """The rollouts' u, v, in_front, in_image (N, T) in `camera`'s image and their (N, T, 2)
        pixels; without a camera, zeros and all-False masks (shared read-only blanks)."""
        if camera is not None:
            u, v, in_front, in_image, pixels = grid_of.projected(camera)
            return (u, v, in_front, in_image), pixels
        n, t = grid_of.xyz[0].shape
        in_front, pixels = self._blanks(n, t)
        u = np.zeros((n, t))
        return (u, u, in_front, in_front), pixels

    def _term_inputs(
        self,
        grid_of: _Candidates,
        goal_xy: np.ndarray,
        current: Twist2D,
        points: np.ndarray,
        free: _Admissible,
        look: _Pixels,
        attention: npt.ArrayLike | None,
        camera: CameraModel | None,
        elapsed_s: float | None,
    ) -> TermInputs:
        """What this step gives the cost terms."""
        x, y, yaw = grid_of.xyz
        lookahead = None
        if camera is not None:
            horizon, times = self.config.horizon_s, self.times

            def lookahead(m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, _Pixels]:
                return grid_of.lookahead(m, horizon, times, camera)

        return TermInputs(
            config=self.config,
            samples=grid_of.samples,
            x=x,
            y=y,
            yaw=yaw,
            times=self.times,
            goal=goal_xy,
            reach_m=self._reach_m,
            current=current,
            points=points,
            clearance=free.clearance,
            pose_clearance=free.pose_clearance,
            zero=free.zero,
            look=look,
            lookahead=lookahead,
            memory=self.memory,
            attention=None if attention is None else np.asarray(attention),
            camera=camera,
            elapsed_s=elapsed_s,
            weights=grid_of.weights,
        )

    def _costs(self, inputs: TermInputs) -> tuple[dict[str, np.ndarray], tuple[str, ...]]:
        """Every registered term whose inputs are there, with its parts, and the terms' names."""
        given = {"attention": inputs.attention, "camera": inputs.camera}
        costs: dict[str, np.ndarray] = {}
        names = []
        for term in COST_TERMS.terms():
            if term.missing(given) is None:
                costs.update(term.compute(inputs))
                names.append(term.name)
        return costs, tuple(names)

    def _total(self, costs: dict[str, np.ndarray], n: int) -> np.ndarray:
        """J = Σ β·cost over the terms with a non-zero weight (in the weights' order)."""
        total = np.zeros(n)
        for name, beta in self._weights.items():
            total = total + beta * costs[name]
        return total

    def _choose(
        self,
        current: Twist2D,
        points: np.ndarray,
        free: _Admissible,
        total: np.ndarray,
        samples: np.ndarray,
    ) -> tuple[int, Twist2D, str]:
        """The admissible candidate of least J (ties: the first), or a braking stop and why."""
        if free.admissible.any():
            # without points every candidate is admissible
            masked = np.where(free.admissible, total, np.inf) if len(points) else total
            chosen = int(np.argmin(masked))
            return chosen, Twist2D(float(samples[chosen, 0]), float(samples[chosen, 1])), ""
        reason = self._reason(points, free.collides, free.can_stop)
        return -1, braking_stop(current, self.config), reason

    def _lidar(
        self, grid_of: _Candidates, points: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """First hits (N,), clearance (N,) and, for clearance.reduce=mean, the (N, T) pose
        clearances of the candidates against `points`.

        Kept (read-only) in the planner's `RolloutCache`, when it has one: planners of one robot
        on one frame (a replay's methods) share the work.
        """
        cache = self.cache
        key = (self._lidar_sig, grid_of.key, points.shape, points.tobytes())
        hit_ = None if cache is None else cache.lidar(key)
        if hit_ is not None:
            return hit_
        cfg = self.config
        x, y = grid_of.xyz[0], grid_of.xyz[1]
        cos_yaw, sin_yaw = grid_of.cos_yaw, grid_of.sin_yaw
        assert cos_yaw is not None and sin_yaw is not None
        lo, hi = grid_of.box(self._grid_pad)
        grid = DistanceGrid.build(points, lo, hi, cfg.grid_resolution_m, self._offsets)
        flat, slack = grid_of.centre_cells(grid)
        centre = (grid.distance.ravel()[flat], slack)  # grid.lookup, shared by both tests
        hit, centre_dist = first_hits(
            x, y, cos_yaw, sin_yaw, self.footprint, grid, points, centre=centre
        )
        pose_clearance = None
        reach = self._clearance_reach
        if self._by_footprint:
            centre_lo = centre[0] - centre[1]
            args = (x, y, cos_yaw, sin_yaw, self.body, grid, hit, reach, centre_lo)
            if cfg.clearance.reduce == "max":  # only each candidate's smallest is needed
                clearance = footprint_clearance_min(*args, outline=self._outline)
            else:
                pose_clearance = _frozen(footprint_clearance(*args, outline=self._outline))
                clearance = pose_clearance.min(axis=1)
        else:
            clearance = np.minimum(centre_dist.min(axis=1), cfg.clearance_cap_m)
        out = (_frozen(hit), _frozen(clearance), pose_clearance)
        if cache is not None:
            cache.keep_lidar(key, out)
        return out

    def _candidates(self, current: Twist2D, trig: bool) -> _Candidates:
        """The window, samples and rollouts from `current` (read-only), kept for the last few
        distinct velocities: a robot at rest or holding a limit sees the same window again."""
        key = (current.v, current.w, math.copysign(1.0, current.v), math.copysign(1.0, current.w))
        hit = self._grids.get(key)
        cfg, cache = self.config, self.cache
        if hit is None and cache is not None:  # another planner of this geometry made it
            hit = cache.grid((self._grid_sig, key))
            if hit is not None:
                self._keep_grid(key, hit)
        if hit is None:
            window = dynamic_window(current, cfg.robot, cfg.control_period_s)
            v_axis, w_axis = window_axes(window, current, cfg.v_samples, cfg.w_samples)
            samples = _frozen(grid_samples(v_axis, w_axis))  # (N, 2), v-major
            # (3, N, T) x, y, yaw; cos/sin (N, T) only when there are LiDAR points to test
            xyz, cos_yaw, sin_yaw = rollout_grid(v_axis, w_axis, self.times, trig=trig)
            _frozen(xyz)
            hit = _Candidates(
                key, window, v_axis, w_axis, samples, xyz, _frozen(xyz.transpose(1, 2, 0))
            )
            if cos_yaw is not None and sin_yaw is not None:
                hit.sin_yaw, hit.cos_yaw = _frozen(sin_yaw), _frozen(cos_yaw)
            if cache is not None:
                hit = cache.keep_grid((self._grid_sig, key), hit)
            self._keep_grid(key, hit)
        if trig:
            hit.add_trig(self.times)
        return hit

    def _keep_grid(self, key: _VelocityKey, grid: _Candidates) -> None:
        """Keep `grid` as this planner's for the velocity `key` (the last 8)."""
        if len(self._grids) >= 8:
            self._grids.pop(next(iter(self._grids)), None)
        self._grids[key] = grid

    def _free(self, n: int, t: int) -> tuple[np.ndarray, ...]:
        """Read-only per-candidate results of a step without LiDAR points, shared by every such
        step of this shape: first hit T, clearance at its reach, nothing collides, every
        candidate can stop, hit_step -1, and a zero cost."""
        hit = self._nothing.get((n, t))
        if hit is None:
            hit = self._nothing[(n, t)] = (
                _frozen(np.full(n, t)),
                _frozen(np.full(n, self._clearance_reach)),
                _frozen(np.zeros(n, dtype=bool)),
                _frozen(np.ones(n, dtype=bool)),
                _frozen(np.full(n, -1)),
                _frozen(np.zeros(n)),
            )
        return hit

    def _blanks(self, n: int, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Read-only (N, T) False mask and (N, T, 2) NaN pixels for a step without a camera,
        shared by every such step of this shape."""
        hit = self._blank.get((n, t))
        if hit is None:
            mask = _frozen(np.zeros((n, t), dtype=bool))
            pixels = _frozen(np.full((2, n, t), np.nan).transpose(1, 2, 0))
            hit = self._blank[(n, t)] = (mask, pixels)
        return hit

    def _reason(self, points: np.ndarray, collides: np.ndarray, can_stop: np.ndarray) -> str:
        n = len(collides)
        h = self.times[self._collision_steps - 1] if self._collision_steps else 0.0
        parts = [f"no admissible (v, ω) among {n} samples"]
        n_coll = int(collides.sum())
        if n_coll:
            parts.append(f"{n_coll} meet a LiDAR point within {h:.2f} s")
        n_brake = int((~collides & ~can_stop).sum())
        if n_brake:
            parts.append(f"{n_brake} cannot brake before a LiDAR point")
        if len(points):
            nearest = float(np.min(np.hypot(points[:, 0], points[:, 1])))
            parts.append(f"nearest point {nearest:.2f} m from the robot origin")
            if self.footprint.contains(points).any():
                parts.append("a point is inside the footprint now")
        return "; ".join(parts) + "; stopping"
