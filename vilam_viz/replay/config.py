"""Configuration of a replay: the stage configs it composes plus method wiring, `.rrd` and export
settings (presets: configs/replay.yaml, configs/demo.yaml; relative paths via `resolve_path`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field, model_validator

from vilam_viz.config import (
    CONFIGS_DIR,
    PROJECT_ROOT,
    StrictModel,
    resolve_path,
)
from vilam_viz.core.config import MethodsConfig, ModelsConfig, VlmTargetConfig
from vilam_viz.metrics.config import MetricsConfig
from vilam_viz.recording.config import RecordingConfig

__all__ = [
    "DEMO_PRESET",
    "PROJECT_ROOT",
    "REPLAY_PRESET",
    "BookmarkConfig",
    "ExportConfig",
    "GoalConfig",
    "PipelineConfig",
    "ReplayConfig",
    "RerunConfig",
    "resolve_path",
]

REPLAY_PRESET = CONFIGS_DIR / "replay.yaml"
DEMO_PRESET = CONFIGS_DIR / "demo.yaml"


class GoalConfig(StrictModel):
    """The goal the planners steer to at each frame (robot frame)."""

    source: Literal["auto", "recorded", "future", "final"] = Field(
        "auto",
        description="'recorded': the recording's goal topic; 'future': where the recorded robot "
        "was `future_s` later (for recordings without a goal); 'final': where the recording's "
        "odometry ends; 'auto': recorded when present, else 'future'. The run's inputs "
        "statement says which was used",
    )
    future_s: float = Field(5.0, gt=0, description="look-ahead of the 'future' goal, s")
    fallback_distance: float = Field(
        3.0,
        gt=0,
        description="without a goal or odometry, steer to this point straight ahead, m",
    )


class BookmarkConfig(StrictModel):
    """Which frames are listed as failure bookmarks."""

    per_kind: int = Field(3, ge=0, description="worst frames listed per method and kind")
    missed_threshold: float = Field(
        0.5,
        ge=0,
        le=1,
        description="'student missed what the VLM saw': share of A_vlm's mass the student "
        "lacks above this",
    )
    min_target_mass: float = Field(
        0.05,
        ge=0,
        description="ignore frames whose VLM target is (almost) empty: max A_vlm below this",
    )
    command_threshold: float = Field(
        0.2,
        ge=0,
        description="'largest command disagreement': |Δv| + |Δω| above this (m/s + rad/s)",
    )


class RerunConfig(StrictModel):
    """What the `.rrd` holds and how compactly."""

    enabled: bool = Field(True, description="write replay.rrd (False: metrics and figures only)")
    threaded: bool = Field(
        True,
        description="log in a worker thread, overlapping the next frame's models and planners",
    )
    image: Literal["recorded", "jpeg"] = Field(
        "recorded",
        description="'recorded': the recording's own JPEG bytes (no re-encoding); 'jpeg': "
        "re-encode at `image_scale` and `jpeg_quality` (smaller files)",
    )
    image_scale: float = Field(
        1.0, gt=0, le=1, description="'jpeg': image size relative to the camera's"
    )
    jpeg_quality: int = Field(75, ge=10, le=100, description="'jpeg': JPEG quality")
    panels: list[tuple[str, str | None]] = Field(
        default_factory=lambda: list[tuple[str, str | None]](
            [("teacher", "vanp"), ("vlm", "vlm_online"), ("vilam", "vilam")]
        ),
        description="camera views side by side: (map key, method whose candidates are drawn)",
    )
    max_candidates: int | None = Field(
        48, ge=2, description="candidates drawn per camera view, evenly spaced (None: all)"
    )
    candidate_points: int | None = Field(
        10, ge=2, description="points per drawn candidate (None: every rollout pose)"
    )
    world_candidates_method: str | None = Field(
        "vilam",
        description="method whose candidate fan is drawn top-down (others: chosen only)",
    )
    candidates_reach_m: float | None = Field(
        1.0,
        gt=0,
        description="display only: a rollout that ends before the ground the camera sees (a "
        "slow candidate) is continued on its own arc until its path is this far past the first "
        "visible ground (None: draw only the planned rollouts)",
    )
    world_max_candidates: int | None = Field(
        24, ge=2, description="candidates drawn top-down (None: all)"
    )
    scan_points: int | None = Field(
        270, ge=1, description="LiDAR returns drawn per frame (None: all)"
    )
    alpha_max: float = Field(0.6, gt=0, le=1, description="heat-map opacity at A = 1")
    map_display_side: int = Field(
        48,
        ge=8,
        description="maps are logged at most this long side (A_vlm area-averaged down); the "
        "models' native maps are logged as they are and magnified linearly by the viewer",
    )
    human_future_s: float = Field(
        6.0,
        gt=0,
        description="the human's future path drawn over this horizon (longer than the planner's "
        "so a slow human's path reaches the ground the camera sees); Fréchet uses the planner's",
    )
    trail_step_m: float = Field(0.1, gt=0, description="spacing of the driven-path trail, m")


class ExportConfig(StrictModel):
    """What the run directory keeps so `vilam-viz export` needs no models."""

    keyframe_every_s: float = Field(
        0.5, gt=0, description="keep the image and every map once per this period, s"
    )
    rollout_points: int = Field(
        10, ge=2, description="points kept of each method's chosen rollout per frame"
    )


class PipelineConfig(StrictModel):
    """How the offline replay overlaps its stages (the per-frame records do not depend on it)."""

    prefetch: bool = Field(
        True,
        description="decode, goal, models, VLM target and probe labels in a look-ahead thread, "
        "overlapping the planners, metrics and file writes of earlier frames",
    )
    batch_frames: int = Field(
        8,
        ge=1,
        description="frames per batched backbone pass (with prefetch; 1 = one pass per frame, "
        "bit-exact to the sequential path; more: equal to float rounding, docs/replay.md)",
    )
    sink_process: bool | Literal["auto"] = Field(
        "auto",
        description="run the Rerun sink (`make_sinks`) in a child process beside the replay, so "
        "logging does not share the replay's GIL (measured in docs/benchmarks.md; the child "
        "~230 MB beside the replay), started before the models load so its start-up "
        "overlaps theirs; auto: the child when the replay has at least `sink_process_frames` "
        "frames (the recording's index, capped by `max_frames`) and 2 or more cores, else the "
        "thread (a one-frame replay keeps its start-up); docs/replay.md",
    )
    sink_process_frames: int = Field(
        300,
        ge=1,
        description="with sink_process: auto, the frame count from which the child is used",
    )
    perception_process: bool | Literal["auto"] = Field(
        "auto",
        description="with prefetch: decode, models, VLM target and probe labels in a child "
        "process instead of the look-ahead thread, so perception and the planners do not share "
        "one GIL (the same records; the child loads the models, the replay's process does not; "
        "about 0.13 MB a frame travels); auto: the child when the replay has at least "
        "`perception_process_frames` frames and 2 or more cores, else the thread; a caller's "
        "own stack always runs in the thread; docs/replay.md",
    )
    perception_process_frames: int = Field(
        300,
        ge=1,
        description="with perception_process: auto, the frame count from which the child is used",
    )


def _default_variants() -> dict[str, dict[str, str]]:
    return {"full": {}, "no_history": {"vilam": "vilam_no_history"}}


class ReplayConfig(StrictModel):
    """Root of `configs/replay.yaml`: one open-loop replay of a recording."""

    name: str = Field("replay", description="run label (shown in the viewer and metrics.json)")
    recording: RecordingConfig = Field(default_factory=RecordingConfig)
    models: ModelsConfig = Field(default_factory=ModelsConfig)
    vlm: VlmTargetConfig = Field(default_factory=VlmTargetConfig)
    methods: MethodsConfig = Field(default_factory=MethodsConfig)
    variants: dict[str, dict[str, str]] = Field(
        default_factory=lambda: _default_variants(),
        description="ablation variants: name -> {method shown as: method computed}; a variant's "
        "run is logged under /runs/<name>/ on the shared timeline",
    )
    run_variants: list[str] = Field(
        default_factory=list,
        description="variants to log (--variants); empty = one run without a prefix",
    )
    goal: GoalConfig = Field(default_factory=GoalConfig)
    metrics: MetricsConfig = Field(default_factory=MetricsConfig)
    bookmarks: BookmarkConfig = Field(default_factory=BookmarkConfig)
    rerun: RerunConfig = Field(default_factory=RerunConfig)
    export: ExportConfig = Field(default_factory=ExportConfig)
    pipeline: PipelineConfig = Field(default_factory=PipelineConfig)
    max_frames: int | None = Field(None, ge=1, description="stop after this many frames")
    agreement_pairs: list[tuple[str, str]] = Field(
        default_factory=lambda: [("vilam", "vlm"), ("vilam", "teacher"), ("teacher", "vlm")],
        description="attention agreement pairs (student vs VLM target, vs teacher, ...)",
    )

    @model_validator(mode="before")
    @classmethod
    def _layer_variants(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and isinstance(data.get("variants"), Mapping):
            return {**data, "variants": {**_default_variants(), **data["variants"]}}
        return data

    @model_validator(mode="after")
    def _check(self) -> ReplayConfig:
        for v in self.run_variants:
            if v not in self.variants:
                raise ValueError(f"variant {v!r} is not defined; known: {sorted(self.variants)}")
        known = set(self.methods.specs)
        for v, subs in self.variants.items():
            for shown, computed in subs.items():
                if computed not in known:
                    raise ValueError(f"variant {v!r}: method {computed!r} has no spec")
                if shown not in known:
                    raise ValueError(f"variant {v!r}: method {shown!r} has no spec")
        return self

    def computed_methods(self) -> list[str]:
        """Every method planned per frame: `methods.run` plus what the variants substitute."""
        out = list(self.methods.run)
        for v in self.run_variants:
            for shown, computed in self.variants[v].items():
                if shown in out and computed not in out:
                    out.append(computed)
        return out
