"""Plain input records for the logging layer (what a planner produced, what a run contains):
arrays only, so viz never imports planning internals."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vilam_viz.viz.paths import check_name

__all__ = ["CameraPanel", "CandidateSet", "PlanLike", "RunContents"]


class PlanLike(Protocol):
    """The fields of `planning.PlanResult` that the candidate views draw (read-only)."""

    @property
    def pixels(self) -> np.ndarray:
        """(N, T, 2) projected image coordinates of every candidate's rollout."""

    @property
    def pixels_valid(self) -> np.ndarray:
        """(N, T) whether each projected point is in front of the camera and in the image."""

    @property
    def total(self) -> np.ndarray:
        """(N,) total cost of each candidate."""

    @property
    def admissible(self) -> np.ndarray:
        """(N,) whether each candidate is admissible."""

    @property
    def chosen(self) -> int:
        """The chosen candidate's index (-1 when none is admissible)."""

    @property
    def trajectories(self) -> np.ndarray:
        """(N, T, 3) robot-frame rollouts (x, y, yaw)."""


@dataclass(frozen=True)
class CandidateSet:
    """One planner call's candidates."""

    # `pixels` (N, T, 2) projected image coordinates with `valid` (N, T) (in front of the camera and
    # inside the image); `cost` (N,) total cost (inf allowed for inadmissible ones); `admissible`
    # (N,); `chosen` the index of the chosen candidate or None/-1 when none was admissible.
    # `trajectories` (N, T, 2+) are the robot-frame rollouts (x, y[, yaw]) for the top-down view;
    # optional.

    pixels: np.ndarray
    valid: np.ndarray
    cost: np.ndarray
    admissible: np.ndarray
    chosen: int | None = None
    trajectories: np.ndarray | None = None

    def __post_init__(self) -> None:
        px = np.asarray(self.pixels, dtype=np.float32)
        n = px.shape[0] if px.ndim == 3 else -1
        if px.ndim != 3 or px.shape[2] != 2:
            raise ValueError(f"pixels must be (N, T, 2); got {px.shape}")
        valid = np.asarray(self.valid, dtype=bool)
        cost = np.asarray(self.cost, dtype=np.float64).reshape(-1)
        adm = np.asarray(self.admissible, dtype=bool).reshape(-1)
        if valid.shape != px.shape[:2] or len(cost) != n or len(adm) != n:
            raise ValueError(
                f"candidate arrays disagree: pixels {px.shape}, valid {valid.shape}, "
                f"cost {cost.shape}, admissible {adm.shape}"
            )
        chosen = None if self.chosen is None or int(self.chosen) < 0 else int(self.chosen)
        if chosen is not None and chosen >= n:
            raise ValueError(f"chosen index {chosen} out of range for {n} candidates")
        traj = None
        if self.trajectories is not None:
            traj = np.asarray(self.trajectories, dtype=np.float32)
            if traj.ndim != 3 or traj.shape[0] != n or traj.shape[2] < 2:
                raise ValueError(f"trajectories must be (N, T, 2+) with N = {n}; got {traj.shape}")
        object.__setattr__(self, "pixels", px)
        object.__setattr__(self, "valid", valid)
        object.__setattr__(self, "cost", cost)
        object.__setattr__(self, "admissible", adm)
        object.__setattr__(self, "chosen", chosen)
        object.__setattr__(self, "trajectories", traj)

    def __len__(self) -> int:
        return int(self.pixels.shape[0])

    @classmethod
    def from_plan(cls, plan: PlanLike) -> CandidateSet:
        """From the planner's `PlanResult` (read by attribute: viz does not import planning)."""
        return cls(
            pixels=plan.pixels,
            valid=plan.pixels_valid,
            cost=plan.total,
            admissible=plan.admissible,
            chosen=plan.chosen,
            trajectories=plan.trajectories,
        )


@dataclass(frozen=True)
class CameraPanel:
    """One camera view: the image with one attention map and one planner's candidates."""

    map_key: str  # e.g. "teacher", "vlm", "vilam" -> /camera/attention/<map_key>
    method: str | None  # planner whose candidates are drawn here -> /camera/plan/<method>
    title: str | None = None

    def __post_init__(self) -> None:
        check_name(self.map_key)
        if self.method is not None:
            check_name(self.method)


@dataclass(frozen=True)
class RunContents:
    """What a run logs; drives both the blueprint and the static plot styling."""

    # `variants` lists ablation runs logged under /runs/<variant>/ on one timeline (empty for a
    # single run without a prefix).

    panels: Sequence[CameraPanel] = (
        CameraPanel("teacher", "vanp"),
        CameraPanel("vlm", "vlm_online"),
        CameraPanel("vilam", "vilam"),
    )
    methods: Sequence[str] = ("dwa_lidar", "vlm_online", "vanp", "vilam")
    has_human: bool = True  # recorded human command and path (open loop), expert path (closed loop)
    cost_terms: Sequence[str] = ("goal", "social")
    agreement_pairs: Sequence[str] = ("vilam_vs_vlm", "vilam_vs_teacher", "teacher_vs_vlm")
    agreement_measures: Sequence[str] = ("cosine", "ssim")
    error_metrics: Sequence[str] = ("dv", "dw", "frechet")
    latency_stages: Sequence[str] = ("teacher", "student", "vlm", "planner", "total")
    has_world: bool = True
    variants: Sequence[str] = field(default_factory=tuple)
    world_center: tuple[float, float] | None = None  # top-down eye target (x, y); None: origin
    world_height: float = 25.0  # top-down eye height, m
    v_range: tuple[float, float] = (0.0, 1.0)  # the robot's speed limits, m/s (the v plot's axis)
    human_label: str | None = None  # the human's series name (None: `method_label("human")`)

    def __post_init__(self) -> None:
        for name in [*self.methods, *self.cost_terms, *self.agreement_pairs, *self.variants]:
            check_name(name)
