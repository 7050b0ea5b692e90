"""The per-frame record of a run (frozen, typed) and what a run is and how it ended."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.config import StrictModel
from vilam_viz.core.stack import StepResult
from vilam_viz.geometry import Size
from vilam_viz.metrics import Bookmark
from vilam_viz.recording.frame import Frame
from vilam_viz.types import Pose2D, Twist2D

__all__ = [
    "END_FAILED",
    "END_GOAL",
    "FrameResult",
    "MethodFrame",
    "RunInfo",
    "RunStatus",
    "RunSummary",
]

RunStatus = Literal["complete", "interrupted", "failed"]

# A closed-loop run's final record event kinds: (kind, "<method>: episode ended: <outcome> at t = … s").
END_GOAL = "goal_reached"
END_FAILED = "episode_failed"


@dataclass(frozen=True)
class MethodFrame:
    """One method at one frame: its command, the chosen candidate and how it compares."""

    command: Twist2D
    chosen: int  # -1: no admissible candidate (the command is a braking stop)
    rollout: np.ndarray | None  # (T, 3) robot-frame chosen rollout, None without a choice
    times: np.ndarray  # (T,) rollout times, s
    terms: dict[str, float]  # cost terms of the chosen candidate (β-weighted names) + total
    admissible: float  # share of admissible candidates
    dv: float | None  # |Δv| against the human's command
    dw: float | None  # |Δω|
    frechet: float | None  # chosen rollout vs the human's actual path over the same horizon


@dataclass(frozen=True)
class FrameResult:
    """Everything computed at one frame (what sinks log or store); never changed once made."""

    index: int
    stamp_ns: int
    time_s: float  # since the first replayed frame
    frame: Frame  # for the recorded image bytes, scan and ground truth
    camera: CameraModel
    pose: Pose2D | None
    human: Twist2D | None  # the human's (teleop) command held at this frame
    human_future: np.ndarray  # (M, 2) where the recorded robot went next (robot frame), over
    #                           rerun.human_future_s for display; Fréchet uses each plan's times
    human_future_times: np.ndarray  # (M,) s after this frame
    goal: np.ndarray  # (2,) the planners' goal, robot frame
    goal_source: str  # "recorded", "future" or "ahead"
    step: StepResult | None  # None: a closed-loop step between plans (the command is held)
    methods: Mapping[str, MethodFrame | None]  # None: the method's map was unavailable
    columns: Mapping[str, float | None]  # the flat per-frame metrics (metrics.json's keys)
    events: tuple[tuple[str, str], ...] = ()  # (kind, text) live bookmarks
    applied: Twist2D | None = None  # closed loop: the command sent to the robot at this frame

    @property
    def image_size(self) -> Size:
        """The camera image's size."""
        return Size(width=self.camera.width, height=self.camera.height)


@dataclass(frozen=True)
class RunInfo:
    """What a run is, known before its first frame."""

    name: str
    recording: str
    recording_id: str
    methods: Sequence[str]  # computed methods
    maps: Sequence[str]
    variants: Mapping[str, Mapping[str, str]]  # variant -> {shown method: computed method}
    notes: Sequence[str]  # what is real and what is a stand-in
    vlm_source: str
    has_ground_truth: bool
    config: StrictModel  # the run's resolved config (a ReplayConfig, or an EvaluateConfig)
    # the inputs statement: per role found / derived / assumed / absent, with what it costs
    inputs: Sequence[Mapping[str, Any]] = ()


@dataclass
class RunSummary:
    """How a run ended, with its summaries and bookmarks (what `metrics.json` holds)."""

    status: RunStatus
    frames: int
    duration_s: float  # recording time covered
    wall_s: float
    summary: dict[str, dict[str, Any]]
    bookmarks: list[Bookmark]
    paths: dict[str, str] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        """Frames per wall-clock second."""
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0

    def mean(self, column: str) -> float | None:
        """The mean of a column's summary (None when absent)."""
        s = self.summary.get(column)
        return None if s is None else s.get("mean")
