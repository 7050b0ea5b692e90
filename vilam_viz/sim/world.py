"""The static world of one trial: a scenario config with every `[lo, hi]` drawn for a seed."""

# `build_world(cfg, seed)` is the only place randomness enters a trial's layout, so the same
# (scenario, seed) always gives the same obstacles, people, start, goal and light.

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from vilam_viz.errors import SimError
from vilam_viz.groundtruth import ObstacleGT
from vilam_viz.sim.config import GroundBand, Num, ObstacleSpec, ScenarioConfig
from vilam_viz.sim.figures import Appearance, random_appearance
from vilam_viz.sim.shapes import (
    Footprint,
    Obstacle,
    build_obstacle,
    default_colour,
    default_size,
    lidar_segments,
)
from vilam_viz.types import Pose2D


@dataclass(frozen=True)
class PersonInit:
    """A pedestrian as the trial starts: where, how and whither."""

    id: int
    state: str  # walking / standing / sitting
    path: np.ndarray  # (N, 2) start then waypoints
    speed: float
    start_delay_s: float
    at_goal: str
    yaw: float
    height: float
    look: Appearance
    trigger_x: float | None = None  # the start delay counts from the robot's x reaching this


@dataclass(frozen=True)
class Lighting:
    """The trial's light, drawn from the config; `brightness_at(t)` adds the slow swing."""

    brightness: float
    gamma: float
    cast: tuple[float, float, float]
    noise_std: float
    amplitude: float
    period_s: float
    phase: float
    sun: np.ndarray  # (3,) unit vector towards the sun, world frame
    ambient: float

    def brightness_at(self, t: float) -> float:
        """The brightness at time `t` (s), varying sinusoidally when `amplitude` > 0."""
        if self.amplitude <= 0:
            return self.brightness
        return self.brightness * (
            1.0 + self.amplitude * math.sin(2 * math.pi * t / self.period_s + self.phase)
        )


@dataclass(frozen=True)
class World:
    """Everything static about a trial plus the people's initial states."""

    config: ScenarioConfig
    seed: int
    start: Pose2D
    goal: tuple[float, float]
    obstacles: list[Obstacle]
    people: list[PersonInit]
    lighting: Lighting
    bands: list[GroundBand]
    lidar_segments: np.ndarray  # (S, 4) static segments in the scan plane

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.config.name

    def obstacles_gt(self) -> list[ObstacleGT]:
        """The static obstacles as ground-truth records."""
        return [
            ObstacleGT(
                id=o.id,
                kind=o.kind,
                polygon=[(round(float(px), 4), round(float(py), 4)) for px, py in o.polygon],
                height=round(float(o.height), 4),
            )
            for o in self.obstacles
        ]


def trial_rng(cfg: ScenarioConfig, seed: int) -> np.random.Generator:
    """A generator fixed by (scenario name, seed): stable across runs and platforms."""
    return np.random.default_rng([int(seed), zlib.crc32(cfg.name.encode())])


def _draw(rng: np.random.Generator, value: Num | None, default: float = 0.0) -> float:
    if value is None:
        return default
    if isinstance(value, tuple):
        lo, hi = value
        return float(rng.uniform(lo, hi))
    return float(value)


def _obstacle(rng: np.random.Generator, spec: ObstacleSpec, oid: int) -> list[Obstacle]:
    length0, width0, height0 = default_size(spec.kind)
    x, y, yaw = _draw(rng, spec.x), _draw(rng, spec.y), _draw(rng, spec.yaw)
    length = _draw(rng, spec.length, length0)
    width = _draw(rng, spec.width, width0)
    height = _draw(rng, spec.height, height0)
    present = rng.random() < spec.probability
    if not present:
        return []
    colour = spec.colour or default_colour(spec.kind)
    return build_obstacle(oid, spec.kind, Footprint(x, y, yaw, length, width, height), colour)


def build_world(cfg: ScenarioConfig, seed: int) -> World:
    """Draw one trial of a scenario (positions, timings, people, light) from its seed."""
    rng = trial_rng(cfg, seed)
    start = Pose2D(_draw(rng, cfg.start.x), _draw(rng, cfg.start.y), _draw(rng, cfg.start.yaw))
    goal = (_draw(rng, cfg.goal.x), _draw(rng, cfg.goal.y))
    obstacles: list[Obstacle] = []
    next_id = 0
    for spec in [*cfg.obstacles, *cfg.decor]:
        made = _obstacle(rng, spec, next_id)
        obstacles += made
        next_id += max(len(made), 1) + (4 if spec.kind == "fence_pillar" else 0)
    people: list[PersonInit] = []
    for i, ps in enumerate(cfg.people):
        if not ps.path:
            raise SimError(
                f"scenario {cfg.name}: person {i} has no path (give at least a position)"
            )
        path = np.array([[_draw(rng, p.x), _draw(rng, p.y)] for p in ps.path], dtype=np.float64)
        if rng.random() < ps.reverse_probability:
            path = path[::-1].copy()
        speed = _draw(rng, ps.speed)
        delay = _draw(rng, ps.start_delay_s)
        yaw = _draw(rng, ps.yaw)
        height = _draw(rng, ps.height)
        look = random_appearance(rng)
        present = rng.random() < ps.probability
        # (drawn after the older fields: a preset without it draws exactly what it drew before)
        trigger = None if ps.trigger_x is None else _draw(rng, ps.trigger_x)
        if not present:
            continue
        if ps.state == "sitting" and ps.chair:
            seat = Footprint(path[0, 0], path[0, 1], yaw, 0.46, 0.46, 0.9)
            obstacles += build_obstacle(next_id, "chair", seat, default_colour("chair"))
            next_id += 1
        people.append(
            PersonInit(
                len(people), ps.state, path, speed, delay, ps.at_goal, yaw, height, look, trigger
            )
        )
    lc = cfg.lighting
    az = _draw(rng, lc.sun_azimuth)
    el = lc.sun_elevation
    sun = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    lighting = Lighting(
        brightness=_draw(rng, lc.brightness),
        gamma=_draw(rng, lc.gamma),
        cast=tuple(float(c) for c in lc.colour_cast),  # type: ignore[arg-type]
        noise_std=lc.noise_std,
        amplitude=_draw(rng, lc.brightness_amplitude),
        period_s=_draw(rng, lc.brightness_period_s),
        phase=float(rng.uniform(0, 2 * math.pi)),
        sun=sun,
        ambient=lc.ambient,
    )
    segs = [lidar_segments(o.parts, cfg.lidar.height) for o in obstacles]
    all_segs = np.concatenate(segs) if segs else np.zeros((0, 4))
    return World(
        cfg, int(seed), start, goal, obstacles, people, lighting, list(cfg.ground), all_segs
    )
