"""The method stack's configuration, shared by both drivers: the teacher and students to load,
where the VLM target comes from, and which planner and map each method uses."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from vilam_viz.config import CONFIGS_DIR, StrictModel, layer_entries, load_config
from vilam_viz.planning.config import PlannerConfig
from vilam_viz.vlm.config import FrontierConfig, MapConfig, OracleConfig

__all__ = [
    "TEACHER_MAP",
    "VLM_MAP",
    "MethodSpec",
    "MethodsConfig",
    "ModelsConfig",
    "StudentSpec",
    "TeacherSpec",
    "VlmTargetConfig",
]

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
    precision: Literal["float32", "bfloat16", "int8", "auto"] | None = Field(
        None,
        description="precision of every model's stream (None: each model's own "
        "inference.precision, float32 for the samples); auto = int8 where the runtime runs it "
        "(onnxruntime, openvino) and its maps are within 0.02 / cosine 0.999 of float32 on "
        "calibration frames (a replay's first frames; else the sample recording's), else "
        "bfloat16 on CPUs with native bf16, else float32",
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
