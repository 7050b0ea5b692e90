"""`SimEnv`: the closed-loop synthetic world; `reset()` gives an observation, `step(Twist2D)` moves
it on."""

# One step is one camera period (10 Hz by default), integrated in odometry-rate substeps: the
# Husky's unicycle with velocity and acceleration limits, the crowd, and the exact footprint
# collision test after every substep. Observations are `Frame`s whose image renders only when
# someone asks for its pixels, so a LiDAR-only planner runs without paying for rendering.

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.errors import SimError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.recording.frame import Frame, LazyImage
from vilam_viz.sim.collision import StaticCollider, rect_circle_distance
from vilam_viz.sim.config import ScenarioConfig, load_scenario
from vilam_viz.sim.expert import Expert
from vilam_viz.sim.ground import GroundTexture
from vilam_viz.sim.lidar import Lidar
from vilam_viz.sim.navgrid import NavField
from vilam_viz.sim.pedestrians import GONE, SITTING, Crowd
from vilam_viz.sim.render import PersonPose, Renderer, SceneState, world_ground
from vilam_viz.sim.world import World, build_world
from vilam_viz.types import Pose2D, Twist2D

T0_NS = 1_700_000_000 * 1_000_000_000  # recordings start at a fixed, plausible ROS time
# A `render_size` image is rendered at this many times its size and area-averaged down: closer to
# the camera image resized than rendering at the size itself (mean |map difference| about half,
# measured on the sample models) for about the same time (the per-object work dominates).
RENDER_SUPERSAMPLE = 2


@dataclass
class _Trial:
    """What one (scenario config, seed) builds, shared by every SimEnv of it in this process: the
    world, the people's route fields and the renderers (by size); none changes once built."""

    cfg: ScenarioConfig  # held, so its id is not reused while the entry lives
    world: World
    routes: dict[Any, NavField] = field(default_factory=dict)
    renderers: dict[tuple[int, int] | None, Renderer] = field(default_factory=dict)


class TrialCache:
    """The last few trials built, by (scenario config object, seed), shared by the `SimEnv`s a
    driver hands it to: environments made from one config object (evaluation loads each
    scenario's once per worker) share their trial, so the five methods of a trial build its
    world, routes and renderer once. A new config object, even an equal one, builds its own (no
    content hashing on every reset). Safe under threads: lookups and inserts hold its lock, and
    what a trial holds is deterministic, so two threads building one route keep equal fields."""

    def __init__(self, keep: int = 8) -> None:
        self._lock = threading.Lock()
        self._keep = keep
        self._trials: dict[tuple[int, int], _Trial] = {}
        self._grounds: dict[tuple[object, ...], GroundTexture] = {}

    def get(self, cfg: ScenarioConfig, seed: int) -> _Trial:
        """The trial of (`cfg`, `seed`), built on first use (the oldest goes beyond the limit)."""
        key = (id(cfg), seed)
        with self._lock:
            hit = self._trials.get(key)
        if hit is not None and hit.cfg is cfg:
            return hit
        made = _Trial(cfg, build_world(cfg, seed))
        with self._lock:
            hit = self._trials.get(key)
            if hit is not None and hit.cfg is cfg:
                return hit
            self._trials[key] = made
            while len(self._trials) > self._keep:
                del self._trials[next(iter(self._trials))]
        return made

    def ground(self, world: World) -> GroundTexture:
        """The ground texture of `world`'s renderers, shared by every trial of its bands and
        bounds (a scenario's trials differ in people, not ground); the last few kept."""
        cfg = world.config
        key = (
            tuple((b.kind, b.y_min, b.y_max) for b in world.bands),
            cfg.ground_default,
            tuple(cfg.bounds),
            cfg.render.texture_m_per_px,
        )
        with self._lock:
            hit = self._grounds.get(key)
        if hit is None:
            hit = world_ground(world)
            with self._lock:
                if len(self._grounds) >= 6:
                    self._grounds.pop(next(iter(self._grounds)))
                hit = self._grounds.setdefault(key, hit)
        return hit


@dataclass
class RenderedImage(LazyImage):
    """A LazyImage whose pixels come from the renderer on first use (format "raw")."""

    source: Callable[[], np.ndarray] | None = field(default=None, repr=False)

    def rgb(self) -> np.ndarray:
        """The pixels, rendered on first use."""
        if self._rgb is None and self.encoded is None:
            if self.source is None:
                raise SimError("this SimEnv was created with render=False: frames have no image")
            self._rgb = self.source()
            self.source = None
        return super().rgb()


@dataclass(frozen=True)
class OdomSample:
    """One odometry/IMU sample inside a step (the recorder writes these at odom rate)."""

    stamp_ns: int
    pose: Pose2D
    twist: Twist2D
    accel: float


@dataclass(frozen=True)
class StepInfo:
    """What happened during a step."""

    t: float
    collision: str | None = None  # "person" / "obstacle" / "curb"
    goal_reached: bool = False
    timeout: bool = False
    frozen: bool = False
    distance_to_goal: float = math.inf
    min_person_distance: float = math.inf
    odometry: tuple[OdomSample, ...] = ()

    @property
    def done(self) -> bool:
        """Whether the episode has ended (collision, goal, timeout or freezing)."""
        return self.collision is not None or self.goal_reached or self.timeout or self.frozen

    @property
    def outcome(self) -> str:
        """How the episode stands: 'collision:<kind>', 'goal', 'frozen', 'timeout' or 'running'."""
        if self.collision:
            return f"collision:{self.collision}"
        if self.goal_reached:
            return "goal"
        if self.frozen:
            return "frozen"
        if self.timeout:
            return "timeout"
        return "running"

    def to_dict(self) -> dict[str, Any]:
        """The step's outcome as JSON-ready values."""
        return {
            "t": self.t,
            "collision": self.collision,
            "goal_reached": self.goal_reached,
            "timeout": self.timeout,
            "frozen": self.frozen,
            "distance_to_goal": self.distance_to_goal,
            "min_person_distance": self.min_person_distance,
            "outcome": self.outcome,
        }


class SimEnv:
    """A closed-loop episode of one scenario trial.

    `SimEnv(2, seed=3)` loads `configs/scenarios/scenario2.yaml` and draws trial 3. `render=False`
    gives frames without images; `scan=False` skips the LiDAR (the expert needs neither).
    `render_size=(w, h)` gives images of that size instead of the camera's (the models' input,
    when nothing else reads the pixels): rendered at twice that size and area-averaged down
    (`RENDER_SUPERSAMPLE`), while `camera` and the frames' camera model stay the full camera's.
    `trials`: a `TrialCache` shared with other environments of the same config object (the
    driver's); None keeps this environment's trial to itself.
    """

    def __init__(
        self,
        scenario: int | str | Path | ScenarioConfig,
        seed: int = 0,
        *,
        render: bool = True,
        scan: bool = True,
        sets: list[str] | tuple[str, ...] = (),
        config: Path | None = None,
        render_size: tuple[int, int] | None = None,
        trials: TrialCache | None = None,
    ) -> None:
        self.cfg = load_scenario(scenario, sets, config)
        self._trials = trials if trials is not None else TrialCache(keep=1)
        self.render_enabled = render
        self.render_size = render_size
        self.scan_enabled = scan
        rates = self.cfg.rates
        self.step_ns = round(1e9 / rates.camera_hz)
        self.substeps = max(1, round(rates.odom_hz / rates.camera_hz))
        self.dt = self.step_ns / 1e9
        self.camera = CameraModel.from_config(self.cfg.camera)
        self._renderer: Renderer | None = None
        self._expert: Expert | None = None
        self.reset(seed)

    # -- episode ----------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> Frame:
        """Start the trial `seed` (the same one again when None) and return the first observation."""
        if seed is not None:
            self.seed = int(seed)
            self._trial = self._trials.get(self.cfg, self.seed)
            self.world: World = self._trial.world
            self._renderer = None
            self._expert = None
            walls = [o.polygon for o in self.world.obstacles if o.kind != "curb"]
            self._walls = walls
            self._route_cache: dict[Any, NavField] = self._trial.routes
            self.collider = StaticCollider(
                [o.polygon for o in self.world.obstacles], [o.kind for o in self.world.obstacles]
            )
            self.lidar = Lidar(self.cfg.lidar, self.world.lidar_segments)
            self._obstacles_gt = self.world.obstacles_gt()
        self.crowd = Crowd(
            self.world.people, self.cfg.crowd, self._walls, self.cfg.bounds, self._route_cache
        )
        self.pose = self.world.start
        self.twist = Twist2D(0.0, 0.0)
        self.command = Twist2D(0.0, 0.0)
        self.index = 0
        self.stamp_ns = T0_NS
        self.collision: str | None = None
        self.done = False
        self._progress: deque[tuple[float, float]] = deque()
        self._best_goal_dist = self.distance_to_goal
        if self._expert is not None:
            self._expert.reset()
        start_hit = self.collider.hit(self.pose, self.cfg.robot.length, self.cfg.robot.width)
        if start_hit is not None:
            raise SimError(
                f"scenario {self.cfg.name} seed {self.seed}: the robot starts inside an {start_hit}"
            )
        return self.observation()

    @property
    def t(self) -> float:
        """Time since the episode started, s."""
        return (self.stamp_ns - T0_NS) / 1e9

    @property
    def goal(self) -> Pose2D:
        """The goal as a pose (heading 0)."""
        gx, gy = self.world.goal
        return Pose2D(gx, gy, math.atan2(gy - self.world.start.y, gx - self.world.start.x))

    @property
    def distance_to_goal(self) -> float:
        """Straight-line distance from the robot to the goal, m."""
        return math.hypot(self.world.goal[0] - self.pose.x, self.world.goal[1] - self.pose.y)

    @property
    def renderer(self) -> Renderer:
        """The camera renderer (made on first use)."""
        if self._renderer is None:
            made = self._trial.renderers
            if self.render_size not in made:
                made[self.render_size] = self._make_renderer(self.world)
            self._renderer = made[self.render_size]
        return self._renderer

    def _make_renderer(self, world: World) -> Renderer:
        size = None
        if self.render_size is not None:
            w, h = self.render_size
            size = (
                min(RENDER_SUPERSAMPLE * w, self.camera.width),
                min(RENDER_SUPERSAMPLE * h, self.camera.height),
            )
        return Renderer(world, self.camera, self._trials.ground(world), size=size)

    def _renderer_for(self, world: World) -> Renderer:
        """The renderer of `world` (built on first use; a frame kept past a reset still renders its own trial)."""
        if world is self.world:
            return self.renderer
        return self._make_renderer(world)

    def _render(self, world: World, scene: SceneState) -> np.ndarray:
        """The image of `scene`: the camera's, or at `render_size` (rendered larger, area-averaged)."""
        rgb = self._renderer_for(world).render(scene)
        if self.render_size is not None and (rgb.shape[1], rgb.shape[0]) != self.render_size:
            rgb = cv2.resize(rgb, self.render_size, interpolation=cv2.INTER_AREA)
        return rgb

    @property
    def expert(self) -> Expert:
        """The expert driver of this trial (made on first use)."""
        if self._expert is None:
            self._expert = Expert(self.world, self.cfg.robot, self.cfg.expert, self.dt)
        return self._expert

    def expert_command(self) -> Twist2D:
        """What the expert (the stand-in human teleoperator) would command now."""
        return self.expert.command(self.pose, self.twist, self.crowd)

    def step(self, cmd: Twist2D) -> tuple[Frame, bool, StepInfo]:
        """Apply `cmd` for one camera period; returns (observation, done, info)."""
        if self.done:
            raise SimError("step() after the episode ended; call reset()")
        r = self.cfg.robot
        self.command = Twist2D(float(cmd.v), float(cmd.w))
        v_cmd = max(r.v_min, min(r.v_max, float(cmd.v)))
        w_cmd = _clip(float(cmd.w), r.w_max)
        sub_dt = self.dt / self.substeps
        step_start = T0_NS + self.index * self.step_ns
        odom: list[OdomSample] = []
        min_person = math.inf
        # people move at the control rate; collisions are checked at every odometry substep
        # against their positions interpolated along the step
        p_before = self.crowd.pos.copy()
        vel0 = np.array(
            [self.twist.v * math.cos(self.pose.yaw), self.twist.v * math.sin(self.pose.yaw)]
        )
        self.crowd.step(self.dt, np.array([self.pose.x, self.pose.y]), vel0)
        present = self.crowd.present
        # the present people's positions and radii: what every substep's test reads
        if np.count_nonzero(present) == len(present):
            p_after, radius = self.crowd.pos, self.crowd.radius
        else:
            p_before = p_before[present]
            p_after, radius = self.crowd.pos[present], self.crowd.radius[present]
        delta = p_after - p_before
        for k in range(self.substeps):
            v0 = self.twist.v
            v = v0 + _clip(v_cmd - v0, r.a_max * sub_dt)
            w = self.twist.w + _clip(w_cmd - self.twist.w, r.alpha_max * sub_dt)
            self.pose = _integrate(self.pose, v, w, sub_dt)
            self.twist = Twist2D(v, w)
            self.stamp_ns = step_start + (k + 1) * self.step_ns // self.substeps
            odom.append(OdomSample(self.stamp_ns, self.pose, self.twist, (v - v0) / sub_dt))
            f = (k + 1) / self.substeps
            hit, dmin = self._collision(p_before + f * delta, radius)
            min_person = min(min_person, dmin)
            if hit is not None:
                self.collision = hit
                break
        self.index += 1
        d_goal = self.distance_to_goal
        goal = self.collision is None and d_goal <= self.cfg.goal_tolerance
        timeout = self.t >= self.cfg.timeout_s - 1e-9
        frozen = self._frozen(d_goal)
        info = StepInfo(
            self.t,
            self.collision,
            goal,
            timeout and not goal,
            frozen and not goal,
            d_goal,
            min_person,
            tuple(odom),
        )
        self.done = info.done
        return self.observation(), self.done, info

    def _collision(self, people_xy: np.ndarray, radius: np.ndarray) -> tuple[str | None, float]:
        """What the robot touches now ("person", "obstacle", "curb" or None), and its smallest
        distance to the people present, at `people_xy` with `radius` ((P, 2) and (P,))."""
        r = self.cfg.robot
        dmin = math.inf
        if len(people_xy):
            d = rect_circle_distance(self.pose, r.length, r.width, people_xy) - radius
            dmin = float(d.min())
            if dmin <= 0.0:
                return "person", dmin
        return self.collider.hit(self.pose, r.length, r.width), dmin

    def _frozen(self, d_goal: float) -> bool:
        """No progress of freeze_progress_m towards the goal within freeze_s."""
        self._best_goal_dist = min(self._best_goal_dist, d_goal)
        self._progress.append((self.t, self._best_goal_dist))
        while self._progress and self._progress[0][0] < self.t - self.cfg.freeze_s - 1e-9:
            self._progress.popleft()
        if self.t < self.cfg.freeze_s:
            return False
        return self._progress[0][1] - self._best_goal_dist < self.cfg.freeze_progress_m

    # -- observation ------------------------------------------------------------------------

    def ground_truth(self) -> GroundTruth:
        """The world's true state now (robot, people, obstacles, goal)."""
        return GroundTruth(
            stamp_ns=self.stamp_ns,
            scenario=self.cfg.name,
            robot=(round(self.pose.x, 5), round(self.pose.y, 5), round(self.pose.yaw, 5)),
            robot_twist=(round(self.twist.v, 5), round(self.twist.w, 5)),
            goal=(round(self.world.goal[0], 4), round(self.world.goal[1], 4)),
            people=self.crowd.ground_truth(),
            obstacles=self._obstacles_gt,
            collision=self.collision,
        )

    def scene_state(self) -> SceneState:
        """A snapshot of everything that moves, for the renderer."""
        cr = self.crowd
        speed = np.linalg.norm(cr.vel, axis=1)
        people = tuple(
            PersonPose(
                float(cr.pos[i, 0]),
                float(cr.pos[i, 1]),
                float(cr.heading[i]),
                float(cr.phase[i]),
                float(speed[i]),
                {0: "walking", 1: "standing", SITTING: "sitting"}[int(cr.mode[i])],
                cr.inits[i].height,
                cr.inits[i].look,
            )
            for i in range(cr.n)
            if cr.mode[i] != GONE
        )
        return SceneState(self.t, self.pose, people, self.index)

    def observation(self) -> Frame:
        """The current observation as a Frame (the image renders when asked for)."""
        image = RenderedImage(format="raw")
        if self.render_enabled:
            world, scene = self.world, self.scene_state()
            image.source = lambda: self._render(world, scene)
        scan = None
        if self.scan_enabled:
            present = self.crowd.present
            rng = np.random.default_rng([self.seed, 17, self.index])
            scan = self.lidar.scan(self.pose, self.crowd.pos[present], self.stamp_ns, rng)
        return Frame(
            index=self.index,
            stamp_ns=self.stamp_ns,
            image=image,
            camera=self.camera,
            pose=self.pose,
            velocity=self.twist,
            command=self.command,
            command_stale=False,
            scan=scan,
            goal=self.goal,
            ground_truth=self.ground_truth(),
            recording_id=f"sim:{self.cfg.name}:seed{self.seed}",
        )


def _clip(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


def _integrate(p: Pose2D, v: float, w: float, dt: float) -> Pose2D:
    """Exact unicycle motion over dt at constant (v, w)."""
    if abs(w) < 1e-9:
        return Pose2D(p.x + v * dt * math.cos(p.yaw), p.y + v * dt * math.sin(p.yaw), p.yaw)
    yaw = p.yaw + w * dt
    r = v / w
    return Pose2D(
        p.x + r * (math.sin(yaw) - math.sin(p.yaw)),
        p.y - r * (math.cos(yaw) - math.cos(p.yaw)),
        math.atan2(math.sin(yaw), math.cos(yaw)),
    )
