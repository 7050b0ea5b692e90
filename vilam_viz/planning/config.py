"""Planner configuration: dynamic window, rollout, admissibility, cost terms and their β weights."""

# Presets live in `configs/planner/*.yaml` (`dwa_lidar`, `social`, `social_paper`) and are read here
# (`planner_presets`, `load_planner_config`), so the planner itself (`dwa.py`) does no I/O. Every
# field is a choice the paper leaves open; the docs' planner page gives the reason for each.

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

from pydantic import ConfigDict, Field, model_validator

from vilam_viz.config import CONFIGS_DIR, StrictModel, load_config
from vilam_viz.errors import PlanningError
from vilam_viz.robot import RobotConfig

SocialReduce = Literal["max", "discounted_max", "mean", "path_integral", "first_crossing"]


class CostWeights(StrictModel):
    """β weights of J = Σ β·cost by term name; every cost is normalised to roughly [0, 1], lower
    is better. Besides the built-in terms below, any registered term (`terms.COST_TERMS`) takes
    a weight under its name (the planner rejects a name no term has)."""

    model_config = ConfigDict(extra="allow", validate_assignment=True)

    goal: float = Field(
        1.0, ge=0, description="β for progress toward the goal (distance + heading)"
    )
    soc: float = Field(
        0.0, ge=0, description="β for the social cost (attention along the path, social.reduce)"
    )
    clearance: float = Field(0.0, ge=0, description="β for the classical LiDAR clearance term")
    velocity: float = Field(0.0, ge=0, description="β for the classical speed term (1 - v/v_max)")

    @model_validator(mode="after")
    def _check_other_weights(self) -> CostWeights:
        extra = self.model_extra or {}
        for name, value in extra.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"weight {name!r} must be a number, got {value!r}")
            if not value >= 0:
                raise ValueError(f"weight {name!r} must be >= 0, got {value!r}")
            extra[name] = float(value)
        return self

    def active(self) -> dict[str, float]:
        """The non-zero weights by cost name."""
        return {k: float(v) for k, v in self.model_dump().items() if v != 0.0}


class SocialCostConfig(StrictModel):
    """How the rollout is looked up in the attention map and reduced to one soc per candidate.

    `reduce` = `max` is the paper's soc (the maximum of A along the projected rollout); the other
    variants weigh where and when along the rollout the map is hot (see `costs.social_cost`).
    """

    reduce: SocialReduce = Field(
        "max",
        description="max: the paper's soc; discounted_max: max of A·w(t), w falling linearly "
        "from 1 now to discount_at_horizon; mean: mean of A over the looked-up poses (time-"
        "weighted: poses are equally spaced in time); path_integral: Σ A·ds / (v_max·horizon) "
        "(distance-weighted exposure); first_crossing: 1 − t/horizon at the first pose with "
        "A >= threshold, 0 if none",
    )
    discount_at_horizon: float = Field(
        1.0, ge=0, le=1, description="discounted_max: weight of a pose at the horizon (1 = max)"
    )
    threshold: float = Field(
        0.5, gt=0, le=1, description="first_crossing: the map value that counts as hot"
    )
    memory_s: float | None = Field(
        None,
        gt=0,
        description="None: each plan reads this frame's map (the paper); τ: the map is also kept "
        "on a robot-centred ground grid, moved by the odometry twist, faded by exp(−period/τ) "
        "and fused by maximum, and soc reads that grid (a hazard stays marked after it leaves "
        "the view), s",
    )
    lookahead_m: float | None = Field(
        None,
        gt=0,
        description="None: the map is read along the rollout itself (the paper); a length: along "
        "each candidate's arc (same curvature ω/v) out to at least this far, so a slow candidate "
        "cannot hide a hazard by stopping short of it (times then scale with the path), m",
    )

    outside_image: Literal["clamp", "ignore", "fill"] = Field(
        "clamp",
        description="points in front of the camera but outside the image: clamp to the nearest "
        "border pixel, ignore them, or use fill_value",
    )
    behind_camera: Literal["ignore", "fill"] = Field(
        "ignore", description="points behind the camera (no projection): ignore or use fill_value"
    )
    fill_value: float = Field(1.0, ge=0, le=1, description="attention given to 'fill' points")
    unseen_soc: float = Field(
        0.0, ge=0, le=1, description="soc of a rollout none of whose points could be looked up"
    )


class ClearanceConfig(StrictModel):
    """How the clearance term measures and prices the distance to LiDAR returns.

    `footprint` (like nav2's inflation layer): d = the exact distance from the robot's rectangle
    (no margin) to the nearest return, minimum along the rollout; cost = 1 (lethal) at d = 0,
    exp(−cost_scaling·d) for 0 < d < inflation_radius_m, 0 beyond. `centre`: the older term,
    1 − min(d_centre, clearance_cap_m)/clearance_cap_m with d_centre from the pose centre.
    The footprint cost of a rollout is that of its worst pose (`reduce` = max) or the mean over
    its poses (`mean`).
    """

    measure: Literal["footprint", "centre"] = Field(
        "footprint",
        description="footprint: distance from the robot's rectangle with an exponential "
        "comfort cost (nav2-like); centre: distance from the pose centre, linear to the cap",
    )
    inflation_radius_m: float = Field(
        0.5, gt=0, description="footprint: returns farther than this from the body cost nothing, m"
    )
    cost_scaling: float = Field(
        10.0,
        ge=0,
        description="footprint: decay rate of exp(−k·d) (nav2's cost_scaling_factor), 1/m",
    )
    reduce: Literal["max", "mean"] = Field(
        "max",
        description="footprint: the rollout's cost is the worst pose's (max; nav2 DWB's default) "
        "or the mean over its poses (a path that moves away from an obstacle costs less)",
    )


class PlannerConfig(StrictModel):
    """Socially aware DWA (Fox et al. 1997 + the ViLAM social term); defaults are a Husky."""

    name: str = Field("social", description="preset label carried into results (e.g. dwa_lidar)")
    robot: RobotConfig = Field(default_factory=RobotConfig, description="limits and footprint")
    control_period_s: float = Field(
        0.1, gt=0, description="time to the next command: the dynamic window's reach, s"
    )
    v_samples: int = Field(11, ge=1, le=201, description="linear-velocity samples in the window")
    w_samples: int = Field(21, ge=1, le=201, description="angular-velocity samples in the window")
    horizon_s: float = Field(3.0, gt=0, description="rollout horizon, s")
    steps: int = Field(30, ge=1, le=1000, description="rollout poses per candidate (t = k·h/steps)")
    footprint_margin_m: float = Field(
        0.05, ge=0, description="safety margin added to each side of the footprint, m"
    )
    collision_horizon_s: float | None = Field(
        None,
        gt=0,
        description="a LiDAR hit before this time makes a candidate inadmissible outright "
        "(None: the whole horizon); later hits only need to leave room to brake",
    )
    grid_resolution_m: float = Field(
        0.05,
        gt=0,
        le=0.5,
        description="cell size of the LiDAR distance grid (broad phase and clearance term), m",
    )
    clearance_cap_m: float = Field(
        1.0,
        gt=0,
        description="clearance.measure=centre: clearance at or beyond this distance costs "
        "nothing, m",
    )
    clearance: ClearanceConfig = Field(
        default_factory=ClearanceConfig, description="how clearance is measured and priced"
    )
    goal_heading_weight: float = Field(
        0.3, ge=0, le=1, description="share of heading error (vs distance) inside the goal cost"
    )
    weights: CostWeights = Field(default_factory=CostWeights, description="β per cost term")
    social: SocialCostConfig = Field(default_factory=SocialCostConfig)

    @model_validator(mode="after")
    def _check_collision_horizon(self) -> PlannerConfig:
        if self.collision_horizon_s is not None and self.collision_horizon_s > self.horizon_s:
            raise ValueError(
                f"collision_horizon_s ({self.collision_horizon_s}) exceeds horizon_s "
                f"({self.horizon_s})"
            )
        return self

    @property
    def step_s(self) -> float:
        """Time between rollout poses, s."""
        return self.horizon_s / self.steps


def planner_presets() -> dict[str, Path]:
    """Preset name -> YAML path for every `configs/planner/*.yaml`."""
    return {p.stem: p for p in sorted((CONFIGS_DIR / "planner").glob("*.yaml"))}


def load_planner_config(method: str | Path, sets: Sequence[str] = ()) -> PlannerConfig:
    """A planner config from a preset name (`dwa_lidar`, `social`, ...) or a YAML file, with
    `--set`-style overrides."""
    if isinstance(method, Path):
        return load_config(PlannerConfig, method, list(sets))
    presets = planner_presets()
    if method not in presets:
        raise PlanningError(f"unknown planner {method!r}; choose from {sorted(presets)}")
    return load_config(PlannerConfig, None, list(sets), preset=presets[method])
