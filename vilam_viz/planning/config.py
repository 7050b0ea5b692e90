"""Planner configuration: dynamic window, rollout, admissibility, cost terms and their β weights.

Presets live in `configs/planner/*.yaml` (`dwa_lidar`, `social`); every field here is a choice
the paper leaves open, and the README's planning section gives the reason for each default.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from vilam_viz.config import StrictModel
from vilam_viz.robot import RobotConfig


class CostWeights(StrictModel):
    """β weights of J = Σ β·cost; every cost is normalised to roughly [0, 1], lower is better."""

    goal: float = Field(
        1.0, ge=0, description="β for progress toward the goal (distance + heading)"
    )
    soc: float = Field(0.0, ge=0, description="β for the social cost: max attention along the path")
    clearance: float = Field(0.0, ge=0, description="β for the classical LiDAR clearance term")
    velocity: float = Field(0.0, ge=0, description="β for the classical speed term (1 - v/v_max)")

    def active(self) -> dict[str, float]:
        """The non-zero weights by cost name."""
        return {k: float(v) for k, v in self.model_dump().items() if v != 0.0}


class SocialCostConfig(StrictModel):
    """How the rollout is looked up in the attention map (soc = max of A along the projection)."""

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
        1.0, gt=0, description="clearance at or beyond this distance costs nothing, m"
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
