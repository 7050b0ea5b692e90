"""Small hand-made worlds for the simulator tests: one obstacle or person straight ahead of the robot."""

from __future__ import annotations

from typing import Any

import pytest

from vilam_viz.sim.config import ScenarioConfig


def single_world(
    obstacles: list[dict[str, Any]] | None = None,
    people: list[dict[str, Any]] | None = None,
    **kw: Any,
) -> ScenarioConfig:
    """An empty paved square with the robot at the origin facing +x and the goal 10 m ahead."""
    data: dict[str, Any] = {
        "name": "testworld",
        "bounds": (-3.0, 14.0, -5.0, 5.0),
        "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        "goal": {"x": 10.0, "y": 0.0},
        "ground_default": "paving",
        "obstacles": obstacles or [],
        "people": people or [],
        "lidar": {"noise_std": 0.0},
        **kw,
    }
    return ScenarioConfig.model_validate(data)


@pytest.fixture
def make_world():
    return single_world
