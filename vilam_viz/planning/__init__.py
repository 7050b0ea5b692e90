"""Planning stage: the socially aware DWA (numpy only; no rerun, no torch)."""

# `make_planner("social").plan(goal, velocity, attention=A, camera=cam, scan=scan)` returns a
# `PlanResult` holding every candidate, its rollout, pixels and costs, and the chosen command.
# `dwa.py` is the pure planner (no I/O); presets are read by `config.load_planner_config`.

from __future__ import annotations

from pathlib import Path

from vilam_viz.errors import PlanningError
from vilam_viz.planning.config import (
    ClearanceConfig,
    CostWeights,
    PlannerConfig,
    SocialCostConfig,
    load_planner_config,
    planner_presets,
)
from vilam_viz.planning.dwa import DwaPlanner, PlanResult, RolloutCache, goal_in_robot_frame
from vilam_viz.planning.terms import COST_TERMS, CostTerm, TermInputs, cost_term

__all__ = [
    "COST_TERMS",
    "ClearanceConfig",
    "CostTerm",
    "CostWeights",
    "DwaPlanner",
    "PlanResult",
    "PlannerConfig",
    "RolloutCache",
    "SocialCostConfig",
    "TermInputs",
    "cost_term",
    "goal_in_robot_frame",
    "load_planner_config",
    "make_planner",
    "planner_presets",
]


def make_planner(
    method: str | Path | PlannerConfig,
    sets: tuple[str, ...] | list[str] = (),
    *,
    cache: RolloutCache | None = None,
) -> DwaPlanner:
    """A planner from a config object, or from a preset name (`dwa_lidar`, `social`,
    `social_paper`) or YAML file read through `load_planner_config`; `cache` is shared with
    the other planners given it (None: the planner computes its own)."""
    if isinstance(method, PlannerConfig):
        if sets:
            raise PlanningError("make_planner: --set overrides need a preset name or a YAML path")
        return DwaPlanner(method, cache=cache)
    return DwaPlanner(load_planner_config(method, sets), cache=cache)
