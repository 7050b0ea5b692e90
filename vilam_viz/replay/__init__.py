"""Replay stage: steps a Frame stream (open loop) through maps and planners and hands per-frame
results to sinks (metrics/figure data in the run directory, Rerun via `replay.rerun_sink`).

`replay.methods` is the per-method map+planner stack that the closed-loop evaluation reuses.
Rerun is imported only by `replay.rerun_sink` (DESIGN.md: replay itself does not import viz).
"""

from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.methods import MethodStack, Observation, StepResult, VlmTarget

__all__ = ["MethodStack", "Observation", "ReplayConfig", "StepResult", "VlmTarget"]
