"""Thresholds of the episode and per-frame metrics (a section of the replay/evaluate configs)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from vilam_viz.config import StrictModel
from vilam_viz.robot import RobotConfig

_ROBOT = RobotConfig()


class EpisodeMetricsConfig(StrictModel):
    """How a closed-loop episode is judged (success, freezing, proxemics)."""

    goal_tolerance: float = Field(
        0.5,
        gt=0,
        description="the goal counts as reached within this distance of the robot origin, m",
    )
    freeze_window_s: float = Field(
        5.0,
        gt=0,
        description="a failed episode whose last window of this length moved less than freeze_distance ended frozen, s",
    )
    freeze_distance: float = Field(
        0.1,
        gt=0,
        description="displacement below which the robot counts as frozen over freeze_window_s, m",
    )
    personal_space: float = Field(
        1.2,
        gt=0,
        description="Hall's personal-space radius: time with a person's clearance below it is counted, m",
    )
    intimate_space: float = Field(
        0.45,
        gt=0,
        description="Hall's intimate-space radius: time with a person's clearance below it is counted, m",
    )
    person_distance: Literal["clearance", "centre"] = Field(
        "clearance",
        description="'clearance': from the robot's rectangular footprint to the person's body circle; 'centre': between centres",
    )
    robot_length: float = Field(
        _ROBOT.length, gt=0, description="footprint length along x for 'clearance', m"
    )
    robot_width: float = Field(
        _ROBOT.width, gt=0, description="footprint width along y for 'clearance', m"
    )
    frechet_resample: float = Field(
        0.05,
        ge=0,
        description="resample both paths at this arc-length step before the discrete Fréchet distance (0: as recorded), m",
    )
    failed_time: Literal["duration", "time_limit", "exclude"] = Field(
        "duration",
        description="time to goal of a failed trial in averages: 'duration' (time until it ended, as the paper's "
        "table averages all trials), 'time_limit' (penalised), 'exclude' (successful trials only)",
    )


class MetricsConfig(StrictModel):
    """Per-frame summaries and bookmarks plus the episode metrics."""

    episode: EpisodeMetricsConfig = Field(default_factory=EpisodeMetricsConfig)
    worst_k: int = Field(5, ge=0, description="how many worst frames each per-frame metric lists")
