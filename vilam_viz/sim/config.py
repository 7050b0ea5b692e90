"""Scenario configs: the world, its people, the light, the sensors and the expert, as typed YAML
presets."""

# A value written as `[lo, hi]` is drawn uniformly per seed (trial), so one preset gives the paper's
# ten trials of a scenario with varied start, goal, timing and people; a plain number is fixed.
# Presets live in `configs/scenarios/scenario{1,2,3,4}.yaml`: the worlds of the v1-v4 tables. A
# versioned world (`world_preset(N, "v2")` -> `scenario<N>_v2.yaml`) is another set of presets
# with its own name, so its trials are drawn from their own generator and the old ones stay as
# they were.

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from vilam_viz.camera import CameraConfig
from vilam_viz.config import CONFIGS_DIR, StrictModel, load_config
from vilam_viz.errors import ConfigError
from vilam_viz.robot import RobotConfig

SCENARIOS_DIR = CONFIGS_DIR / "scenarios"

Num = float | tuple[float, float]
"""A fixed value, or `[lo, hi]` drawn uniformly per seed."""

Colour = tuple[int, int, int]

ObstacleSpecKind = Literal[
    "box",
    "fence",
    "pillar",
    "fence_pillar",
    "chair",
    "table",
    "curb",
    "wall",
    "tree",
    "lamp",
    "bench",
]
GroundKind = Literal["asphalt", "paving", "grass", "tiles", "concrete", "gravel"]


class Point(StrictModel):
    """A planar point whose coordinates may each be drawn per seed."""

    x: Num = Field(0.0, description="world x, m (or [lo, hi])")
    y: Num = Field(0.0, description="world y, m (or [lo, hi])")


class StartPose(Point):
    yaw: Num = Field(0.0, description="heading, rad (or [lo, hi])")


class GroundBand(StrictModel):
    """A strip of ground surface between two world-y values (bands run along world x)."""

    kind: GroundKind = Field(description="surface texture")
    y_min: float = Field(description="lower world y of the band, m")
    y_max: float = Field(description="upper world y of the band, m")


class ObstacleSpec(StrictModel):
    """A static obstacle centred at (x, y), `length` along its yaw, `width` across it."""

    kind: ObstacleSpecKind
    x: Num = 0.0
    y: Num = 0.0
    yaw: Num = Field(0.0, description="rotation of the length axis from world x, rad")
    length: Num | None = Field(None, description="extent along yaw, m (kind default if omitted)")
    width: Num | None = Field(None, description="extent across yaw, m (kind default if omitted)")
    height: Num | None = Field(None, description="height, m (kind default if omitted)")
    colour: Colour | None = Field(None, description="base RGB colour (kind default if omitted)")
    probability: float = Field(1.0, ge=0, le=1, description="chance the obstacle is present")


class PersonSpec(StrictModel):
    """One pedestrian. Walking people follow `path` (start, waypoints..., goal) by social force."""

    state: Literal["walking", "standing", "sitting"] = "walking"
    path: list[Point] = Field(
        default_factory=list,
        description="start then waypoints (walking); the first point is the position otherwise",
    )
    speed: Num = Field((1.0, 1.3), description="preferred walking speed, m/s")
    start_delay_s: Num = Field(0.0, description="time the person waits at the start, s")
    at_goal: Literal["stop", "return", "vanish"] = Field(
        "stop", description="what a walker does at its last point"
    )
    yaw: Num = Field(0.0, description="facing of a standing or sitting person, rad")
    height: Num = Field((1.6, 1.85), description="body height, m")
    probability: float = Field(1.0, ge=0, le=1, description="chance the person is present")
    reverse_probability: float = Field(
        0.0,
        ge=0,
        le=1,
        description="chance the path is walked backwards (crossing from the other side)",
    )
    chair: bool = Field(True, description="a sitting person gets a chair under them")
    trigger_x: Num | None = Field(
        None,
        description="a walker's start delay counts from the moment the robot's world x first "
        "reaches this value (m), so it crosses when the robot is near; None: from t = 0",
    )


class CrowdConfig(StrictModel):
    """Social-force parameters (Helbing & Molnár 1995, anisotropic variant)."""

    tau: float = Field(0.5, gt=0, description="relaxation time towards the desired velocity, s")
    radius: float = Field(0.25, gt=0, description="body radius for collisions, m")
    a_person: float = Field(2.1, description="person-person repulsion strength, m/s^2")
    b_person: float = Field(0.3, gt=0, description="person-person repulsion range, m")
    a_obstacle: float = Field(4.0, description="obstacle repulsion strength, m/s^2")
    b_obstacle: float = Field(0.2, gt=0, description="obstacle repulsion range, m")
    a_robot: float = Field(3.5, description="robot repulsion strength, m/s^2")
    b_robot: float = Field(0.45, gt=0, description="robot repulsion range, m")
    robot_radius: float = Field(0.55, gt=0, description="radius people keep from the robot, m")
    anisotropy: float = Field(0.35, ge=0, le=1, description="weight of forces from behind (lambda)")
    keep_right: float = Field(
        0.6,
        ge=0,
        description="sideways share, to the walker's right, of the push from someone ahead",
    )
    max_speed_factor: float = Field(1.3, gt=1, description="cap on speed relative to preferred")
    stuck_s: float = Field(
        1.0, gt=0, description="held up this long, a walker detours away from the robot, s"
    )
    detour_s: float = Field(2.5, gt=0, description="how long such a detour lasts, s")
    waypoint_tolerance: float = Field(
        0.4, gt=0, description="distance at which a waypoint is reached, m"
    )


class ShadowConfig(StrictModel):
    """Moving soft shadows (clouds, tree canopy) drifting over the ground."""

    enabled: bool = False
    strength: float = Field(0.45, ge=0, le=1, description="darkening inside a shadow")
    scale_m: float = Field(3.0, gt=0, description="typical shadow blob size, m")
    coverage: float = Field(0.45, ge=0, le=1, description="fraction of ground in shadow")
    velocity: tuple[float, float] = Field((0.6, 0.25), description="drift, m/s (world x, y)")


class LightingConfig(StrictModel):
    """Global light: colour and brightness of the image, with an optional slow variation."""

    brightness: Num = Field(1.0, description="image brightness factor")
    gamma: Num = Field(1.0, description="display gamma (>1 darkens mid-tones)")
    colour_cast: tuple[float, float, float] = Field((1.0, 1.0, 1.0), description="RGB gains")
    noise_std: float = Field(0.0, ge=0, description="sensor noise std (grey levels), low light")
    brightness_amplitude: Num = Field(
        0.0, description="brightness swing, a fraction of the brightness (scenario 4; or [lo, hi])"
    )
    brightness_period_s: Num = Field(12.0, description="period of the brightness swing, s")
    sun_azimuth: Num = Field(2.2, description="sun direction in the world frame, rad")
    sun_elevation: float = Field(0.8, gt=0, lt=1.57, description="sun elevation, rad")
    ambient: float = Field(0.55, ge=0, le=1, description="ambient share of object shading")
    shadows: ShadowConfig = Field(default_factory=ShadowConfig)
    sky_top: Colour = (120, 165, 215)
    sky_horizon: Colour = (205, 220, 232)

    @model_validator(mode="after")
    def _positive(self) -> LightingConfig:
        for name in ("brightness", "gamma", "brightness_period_s"):
            value = getattr(self, name)
            if min(value if isinstance(value, tuple) else (value,)) <= 0:
                raise ValueError(f"{name} must be > 0 (got {value!r})")
        amp = self.brightness_amplitude
        amps = amp if isinstance(amp, tuple) else (amp,)
        if min(amps) < 0 or max(amps) > 1:
            raise ValueError(f"brightness_amplitude must be in [0, 1] (got {amp!r})")
        return self


class LidarConfig(StrictModel):
    """A planar 2D LiDAR (Husky front laser) at the robot origin."""

    height: float = Field(0.35, gt=0, description="scan plane height above the ground, m")
    angle_min: float = Field(-2.35619449, description="first beam angle, rad")
    angle_max: float = Field(2.35619449, description="last beam angle, rad")
    beams: int = Field(541, gt=1, description="number of beams")
    range_min: float = Field(0.1, ge=0, description="minimum range, m")
    range_max: float = Field(20.0, gt=0, description="maximum range, m")
    noise_std: float = Field(0.01, ge=0, description="range noise std, m")


class RatesConfig(StrictModel):
    """Message rates in a synthetic recording."""

    camera_hz: float = Field(
        10.0, gt=0, description="camera frames per second (also the control rate)"
    )
    odom_hz: float = Field(50.0, gt=0, description="odometry and IMU messages per second")
    jpeg_quality: int = Field(80, ge=10, le=100, description="JPEG quality of the images")


class RenderConfig(StrictModel):
    """Renderer quality knobs."""

    texture_m_per_px: float = Field(0.025, gt=0, description="ground texture resolution, m/px")
    fog_start_m: float = Field(14.0, gt=0, description="distance where haze starts, m")
    fog_end_m: float = Field(60.0, gt=0, description="distance of full haze, m")
    max_distance_m: float = Field(45.0, gt=0, description="objects beyond this are not drawn, m")
    antialias: bool = Field(True, description="anti-aliased polygon edges")


class ExpertConfig(StrictModel):
    """The expert driver (stand-in for the human teleoperator): a sampling planner over true futures."""

    v_pref: float = Field(0.8, gt=0, description="preferred cruising speed, m/s")
    horizon_s: float = Field(3.0, gt=0, description="look-ahead of each candidate, s")
    dt: float = Field(0.2, gt=0, description="time step of the look-ahead, s")
    n_v: int = Field(7, ge=2, description="speed samples")
    n_w: int = Field(15, ge=3, description="yaw-rate samples")
    replan_s: float = Field(
        0.2, gt=0, description="how often the expert re-plans (a person's reaction time), s"
    )
    w_max: float = Field(1.2, gt=0, description="largest yaw rate the expert uses, rad/s")
    grid_m: float = Field(0.1, gt=0, description="navigation grid cell size, m")
    clearance: float = Field(0.12, ge=0, description="hard margin to static obstacles, m")
    person_clearance: float = Field(0.35, ge=0, description="hard margin to people, m")
    personal_space: float = Field(0.9, gt=0, description="personal-space radius (sigma), m")
    front_space: float = Field(
        1.4, gt=0, description="extra reach of personal space ahead of a walker, s"
    )
    w_goal: float = Field(1.0, description="weight of remaining path length")
    w_heading: float = Field(0.6, description="weight of heading error against the path")
    w_people: float = Field(4.0, description="weight of personal-space intrusion")
    w_right: float = Field(
        1.5, description="extra weight when an oncoming person is passed on the wrong side"
    )
    w_clear: float = Field(0.6, description="weight of closeness to static obstacles")
    w_smooth: float = Field(0.6, description="weight of command changes")
    slow_radius: float = Field(1.5, gt=0, description="distance to the goal where it slows down, m")


class ScenarioConfig(StrictModel):
    """One of the paper's test scenarios as a world, its people and the robot's task."""

    name: str = Field("scenario", description="short name used in recording ids")
    description: str = ""
    bounds: tuple[float, float, float, float] = Field(
        (-4.0, 20.0, -8.0, 8.0), description="navigable area x_min, x_max, y_min, y_max (m)"
    )
    start: StartPose = Field(default_factory=StartPose)
    goal: Point = Field(default_factory=lambda: Point(x=14.0, y=0.0))
    goal_tolerance: float = Field(
        0.5, gt=0, description="distance at which the goal counts reached, m"
    )
    timeout_s: float = Field(60.0, gt=0, description="episode time limit, s")
    freeze_s: float = Field(
        12.0, gt=0, description="no progress for this long counts as freezing, s"
    )
    freeze_progress_m: float = Field(0.3, ge=0, description="progress needed within freeze_s, m")
    ground_default: GroundKind = "asphalt"
    ground: list[GroundBand] = Field(default_factory=list)
    obstacles: list[ObstacleSpec] = Field(default_factory=list)
    decor: list[ObstacleSpec] = Field(
        default_factory=list,
        description="scenery outside the navigable area (still real obstacles)",
    )
    people: list[PersonSpec] = Field(default_factory=list)
    crowd: CrowdConfig = Field(default_factory=CrowdConfig)
    lighting: LightingConfig = Field(default_factory=LightingConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    robot: RobotConfig = Field(default_factory=RobotConfig)
    lidar: LidarConfig = Field(default_factory=LidarConfig)
    rates: RatesConfig = Field(default_factory=RatesConfig)
    render: RenderConfig = Field(default_factory=RenderConfig)
    expert: ExpertConfig = Field(default_factory=ExpertConfig)


def scenario_preset(scenario: int | str | Path) -> Path:
    """The preset file for a scenario number (1-4), a preset name, or a path to a YAML file."""
    if isinstance(scenario, Path) or (
        isinstance(scenario, str) and scenario.endswith((".yaml", ".yml"))
    ):
        path = Path(scenario)
    else:
        key = str(scenario)
        name = f"scenario{key}" if key.isdigit() else key
        path = SCENARIOS_DIR / f"{name}.yaml"
    if not path.exists():
        known = sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))
        raise ConfigError(f"{path}: no such scenario preset; known: {known}")
    return path


def world_preset(scenario: int, world: str | None = None) -> Path:
    """Scenario N's preset in a world: None -> `scenario<N>.yaml` (the worlds of the v1-v4
    tables), a version such as 'v2' -> `scenario<N>_v2.yaml`, a folder -> `<folder>/scenario<N>.yaml`."""
    if world is None:
        return scenario_preset(int(scenario))
    if is_world_folder(world):
        path = Path(world) / f"scenario{int(scenario)}.yaml"
        if not path.exists():
            raise ConfigError(f"{path}: no such scenario preset in world folder {world}")
        return path
    if not world.replace("_", "").isalnum():
        raise ConfigError(f"world {world!r}: expected a version such as v2, or a folder")
    return scenario_preset(f"scenario{int(scenario)}_{world}")


def is_world_folder(world: str) -> bool:
    """Whether `world` names a folder (it has a path separator); a bare word is a version."""
    return "/" in world or "\\" in world


def load_scenario(
    scenario: int | str | Path | ScenarioConfig,
    sets: list[str] | tuple[str, ...] = (),
    config: Path | None = None,
) -> ScenarioConfig:
    """Load a scenario preset (number, name or path), layered with `config` and `--set` overrides."""
    if isinstance(scenario, ScenarioConfig):
        return scenario
    return load_config(ScenarioConfig, config, list(sets), preset=scenario_preset(scenario))
