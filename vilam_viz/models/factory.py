"""The models' one entry point: build or load a teacher, derive a student, by config."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from vilam_viz.config import load_config
from vilam_viz.errors import ModelError
from vilam_viz.models.checkpoint import LoadReport, load_model
from vilam_viz.models.configuration_vanp import PAPER_PRESET, StudentConfig, VanpConfig, VanpPreset
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import VilamStudent, load_student

MODEL_TYPES: dict[str, type[VanpModel]] = {"vanp": VanpModel}


def load_preset(
    config: Path | None = None, sets: Sequence[str] = (), preset: Path | None = PAPER_PRESET
) -> VanpPreset:
    """Resolve a models preset: defaults < `preset` < `config` < `--set` overrides."""
    return load_config(VanpPreset, config, sets, preset=preset)


def build_model(config: VanpConfig) -> VanpModel:
    """A freshly initialised model of `config.type` (seeded by `config.seed`)."""
    cls = MODEL_TYPES.get(config.type)
    if cls is None:
        raise ModelError(f"unknown model type {config.type!r}; choose from {sorted(MODEL_TYPES)}")
    return cls(config)


def load_teacher(
    checkpoint: Path | None, config: VanpConfig | None = None
) -> tuple[VanpModel, LoadReport]:
    """The teacher from a checkpoint (VANP .pth, project dir or .safetensors), eval mode.

    Without a checkpoint the teacher is randomly initialised, and the report says so.
    """
    if checkpoint is None:
        cfg = config or VanpConfig()
        report = LoadReport(Path("<none>"), "random-init", initialised={"all": f"seed {cfg.seed}"})
        return build_model(cfg).eval(), report
    model, report = load_model(Path(checkpoint), config)
    return model.eval(), report


def make_student(
    teacher: VanpModel, config: StudentConfig | None = None, adapters: Path | None = None
) -> VilamStudent:
    """A LoRA student of `teacher`: fresh adapters (maps equal the teacher's) or saved ones."""
    if adapters is not None:
        return load_student(teacher, adapters)
    return VilamStudent(teacher, config)
