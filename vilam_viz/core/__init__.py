"""The shared core of both drivers: an observation, the method stack (maps + a planner per
method), the one step (`step.step_frame`) and its frozen records, and the sink protocol."""

from typing import TYPE_CHECKING

from vilam_viz.lazy import lazy_exports

if TYPE_CHECKING:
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

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        **dict.fromkeys(("Observation",), f"{__name__}.observation"),
        **dict.fromkeys(
            ("FrameResult", "MethodFrame", "RunInfo", "RunSummary"), f"{__name__}.records"
        ),
        **dict.fromkeys(("MethodStack", "StepResult"), f"{__name__}.stack"),
        **dict.fromkeys(("VlmTarget",), f"{__name__}.vlm_target"),
    },
)
