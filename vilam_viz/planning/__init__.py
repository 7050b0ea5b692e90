"""Planning stage: the socially aware DWA (numpy only; no rerun, no torch).

`make_planner("social").plan(goal, velocity, attention=A, camera=cam, scan=scan)` returns a
`PlanResult` holding every candidate, its rollout, pixels and costs, and the chosen command.
"""

from vilam_viz.planning.config import CostWeights, PlannerConfig, SocialCostConfig
from vilam_viz.planning.dwa import (
    DwaPlanner,
    PlanResult,
    goal_in_robot_frame,
    make_planner,
    planner_presets,
)

__all__ = [
    "CostWeights",
    "DwaPlanner",
    "PlanResult",
    "PlannerConfig",
    "SocialCostConfig",
    "goal_in_robot_frame",
    "make_planner",
    "planner_presets",
]
