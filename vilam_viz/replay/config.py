"""Configuration of a replay: the stage configs it composes plus method wiring, `.rrd` and export
settings (presets: configs/replay.yaml, configs/demo.yaml; relative paths via `resolve_path`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from vilam_viz.config import (
    CONFIGS_DIR,
    PROJECT_ROOT,
    StrictModel,
    layer_entries,
    load_config,
    resolve_path,
)
from vilam_viz.metrics.config import MetricsConfig
from vilam_viz.planning.config import PlannerConfig
from vilam_viz.recording.config import RecordingConfig
from vilam_viz.vlm.config import FrontierConfig, MapConfig, OracleConfig

__all__ = [
    "DEMO_PRESET",
    "PROJECT_ROOT",
    "REPLAY_PRESET",
    "BookmarkConfig",
    "ExportConfig",
    "GoalConfig",
    "MethodSpec",
    "MethodsConfig",
    "ModelsConfig",
    "PipelineConfig",
    "ReplayConfig",
    "RerunConfig",
    "StudentSpec",
    "TeacherSpec",
    "VlmTargetConfig",
    "resolve_path",
]

REPLAY_PRESET = CONFIGS_DIR / "replay.yaml"
DEMO_PRESET = CONFIGS_DIR / "demo.yaml"

SMALL_MODELS_PRESET = CONFIGS_DIR / "models" / "vanp_small.yaml"

# Map keys every stack knows besides the students: the teacher's map and the VLM target
# (models.factory.TEACHER_MAP is the same key; this module stays free of torch).
TEACHER_MAP = "teacher"
VLM_MAP = "vlm"


def _planner_preset(name: str) -> PlannerConfig:
    return load_config(PlannerConfig, preset=CONFIGS_DIR / "planner" / f"{name}.yaml")


class TeacherSpec(StrictModel):
    """Where the teacher (VANP) comes from."""

    checkpoint: Path | None = Field(
        None,
        description="teacher checkpoint: a VANP .pth, a project checkpoint folder or .safetensors; "
        "None = randomly initialised from `preset` (a stand-in, said so in the run's notes)",
    )
    preset: Path = Field(
        SMALL_MODELS_PRESET,
        description="models preset (configs/models/*.yaml) giving the architecture when the "
        "checkpoint carries none, or for a random teacher",
    )
    map: Literal["default", "vanp", "history"] = Field(
        "default",
        description="which of the model's maps is the teacher map ('default': the model's "
        "configured `attention`)",
    )


class StudentSpec(StrictModel):
    """One ViLAM student: LoRA adapters over the teacher, or a merged checkpoint."""

    adapters: Path | None = Field(
        None, description="adapter folder written by `vilam-viz distill` (adapters.safetensors)"
    )
    checkpoint: Path | None = Field(
        None, description="a merged student saved as an ordinary project checkpoint"
    )
    use_history: bool | None = Field(
        None,
        description="for an untrained stand-in student (no adapters/checkpoint): False = current "
        "frame only (the 'without image sequence' ablation); None = the teacher's",
    )
    map: Literal["default", "vanp", "history"] = Field(
        "default", description="which of the student's maps is used ('default': its `attention`)"
    )

    @model_validator(mode="after")
    def _one_source(self) -> StudentSpec:
        if self.adapters is not None and self.checkpoint is not None:
            raise ValueError("give a student either adapters or checkpoint, not both")
        return self


def _default_students() -> dict[str, StudentSpec]:
    return {"vilam": StudentSpec(), "vilam_no_history": StudentSpec(use_history=False)}


class ModelsConfig(StrictModel):
    """The teacher and the named students; a student's name is its map key and method name."""

    teacher: TeacherSpec = Field(default_factory=TeacherSpec)
    students: dict[str, StudentSpec] = Field(
        default_factory=lambda: _default_students(),
        description="name -> student; untrained stand-ins (no adapters) have the teacher's maps",
    )
    torch_threads: int | None = Field(
        1,
        ge=1,
        description="torch intra-op threads (1 measured fastest for the small models on a busy "
        "2-core machine; None = torch's default)",
    )
    use_cache: bool = Field(
        True, description="reuse each frame's backbone features across the history window"
    )
    runtime: Literal["auto", "torch", "torch_compile", "onnxruntime", "openvino"] | None = Field(
        None,
        description="runtime of every model's backbone pass (None: each model's own "
        "inference.runtime, torch for the samples); auto = OpenVINO, else ONNX Runtime, else "
        "torch, whichever optional extra is installed (maps within 1e-6 of torch float32)",
    )

    @model_validator(mode="before")
    @classmethod
    def _layer_students(cls, data: Any) -> Any:
        return layer_entries(data, "students", _default_students())


class VlmTargetConfig(StrictModel):
    """Where the VLM target A_vlm comes from at each frame."""

    source: Literal["auto", "oracle", "cache", "none"] = Field(
        "auto",
        description="'cache': an annotation file (`vilam-viz annotate`); 'oracle': the "
        "ground-truth oracle on synthetic recordings (a stand-in for the VLM, not a VLM); "
        "'auto': the cache when `annotations` is set, else the oracle when frames carry ground "
        "truth, else none",
    )
    annotations: Path | None = Field(None, description="annotation cache (JSONL) for 'cache'")
    model: str | None = Field(
        None, description="which model's annotations to use when the cache holds several"
    )
    prompt_version: str | None = Field(None, description="which prompt version, likewise")
    every_s: float = Field(
        0.25,
        gt=0,
        description="oracle: score one frame per this period (as `annotate --every`), held between",
    )
    max_age_s: float = Field(
        0.5, gt=0, description="a held annotation older than this is marked stale, s"
    )
    map_scale: float = Field(
        0.25,
        gt=0,
        le=1,
        description="A_vlm is computed at this fraction of the camera resolution (it is smooth: "
        "sigma is 3 % of the width); 1 = full resolution",
    )
    native_side: int = Field(
        48,
        ge=2,
        description="long side of the native-size A_vlm (agreement, keyframes) when no model "
        "sets the map resolution (runs of dwa_lidar and vlm_online only)",
    )
    frontiers: FrontierConfig = Field(default_factory=FrontierConfig)
    map: MapConfig = Field(default_factory=MapConfig)
    oracle: OracleConfig = Field(default_factory=OracleConfig)


class MethodSpec(StrictModel):
    """A method of the paper's table: a planner preset and the map it uses as social cost."""

    planner: str = Field(..., description="key into `planners`")
    map: str | None = Field(
        None, description="map key ('teacher', 'vlm' or a student's name); None = LiDAR only"
    )


def _default_method_specs() -> dict[str, MethodSpec]:
    return {
        "dwa_lidar": MethodSpec(planner="dwa_lidar", map=None),
        "vlm_online": MethodSpec(planner="social", map=VLM_MAP),
        "vanp": MethodSpec(planner="social", map=TEACHER_MAP),
        "vilam": MethodSpec(planner="social", map="vilam"),
        "vilam_no_history": MethodSpec(planner="social", map="vilam_no_history"),
    }


def _default_planners() -> dict[str, PlannerConfig]:
    return {"dwa_lidar": _planner_preset("dwa_lidar"), "social": _planner_preset("social")}


class MethodsConfig(StrictModel):
    """Which methods run and how each is built (the replay and the closed-loop evaluation)."""

    run: list[str] = Field(
        default_factory=lambda: ["dwa_lidar", "vlm_online", "vanp", "vilam"],
        description="methods planned at every frame",
    )
    specs: dict[str, MethodSpec] = Field(
        default_factory=_default_method_specs, description="method name -> planner and map"
    )
    planners: dict[str, PlannerConfig] = Field(
        default_factory=lambda: _default_planners(),
        description="planner configs by key; an entry named like a preset in configs/planner/ is "
        "layered over that preset",
    )

    @model_validator(mode="before")
    @classmethod
    def _layer(cls, data: Any) -> Any:
        data = layer_entries(data, "specs", _default_method_specs())
        if isinstance(data, Mapping) and isinstance(data.get("planners"), Mapping):
            presets = _default_planners()
            for name in data["planners"]:
                if name not in presets and (CONFIGS_DIR / "planner" / f"{name}.yaml").exists():
                    presets[name] = _planner_preset(name)
            data = layer_entries(data, "planners", presets)
        return data

    @model_validator(mode="after")
    def _check(self) -> MethodsConfig:
        for name in self.run:
            if name not in self.specs:
                raise ValueError(f"method {name!r} has no spec; known: {sorted(self.specs)}")
        for name, spec in self.specs.items():
            if spec.planner not in self.planners:
                raise ValueError(
                    f"method {name!r}: planner {spec.planner!r} not in {sorted(self.planners)}"
                )
        return self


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
    sink_process: bool = Field(
        False,
        description="run the Rerun sink (`make_sinks`) in a child process beside the replay, "
        "so logging does not share the replay's GIL; costs ~0.5 GB and a start-up, and gained "
        "nothing measurable on the shared 2-core machine (docs/benchmarks.md), so off",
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
