"""Replay stage: one step (`step.step_frame`) driven open loop over recordings (`engine`) and closed
loop over a SimEnv (`closed_loop`); records go to sinks given by the caller (never viz itself)."""

from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.observation import Observation
from vilam_viz.replay.records import FrameResult, MethodFrame, RunInfo, RunSummary
from vilam_viz.replay.stack import MethodStack, StepResult
from vilam_viz.replay.vlm_target import VlmTarget

__all__ = [
    "FrameResult",
    "MethodFrame",
    "MethodStack",
    "Observation",
    "ReplayConfig",
    "RunInfo",
    "RunSummary",
    "StepResult",
    "VlmTarget",
]
