"""The shared core of both drivers: an observation, the method stack (maps + a planner per
method), the one step (`step.step_frame`) and its frozen records, and the sink protocol."""

from vilam_viz.core.observation import Observation
from vilam_viz.core.records import FrameResult, MethodFrame, RunInfo, RunSummary
from vilam_viz.core.stack import MethodStack, StepResult
from vilam_viz.core.vlm_target import VlmTarget

__all__ = [
    "FrameResult",
    "MethodFrame",
    "MethodStack",
    "Observation",
    "RunInfo",
    "RunSummary",
    "StepResult",
    "VlmTarget",
]
