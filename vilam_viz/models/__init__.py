"""Attention models: the VANP teacher (ResNet + history Transformer), the LoRA student, their maps."""

# Returns plain tensors/arrays; never imports recording, planning or viz (docs/architecture.md).

# First (the sorted imports keep it first): torch without the collector walking it, `frozen_torch`.
from vilam_viz.models import frozen_torch  # noqa: F401
from vilam_viz.models.attention import normalize_maps, upsample_map
from vilam_viz.models.checkpoint import (
    LoadReport,
    load_checkpoint,
    load_model,
    load_vanp_checkpoint,
    save_checkpoint,
)
from vilam_viz.models.configuration_vanp import (
    PAPER_PRESET,
    SMALL_PRESET,
    StudentConfig,
    VanpConfig,
    VanpPreset,
)
from vilam_viz.models.factory import build_model, load_preset, load_teacher, make_student
from vilam_viz.models.modeling_vanp import AttentionMaps, VanpModel, native_map_size
from vilam_viz.models.modeling_vilam import VilamStudent, load_student
from vilam_viz.models.resnet import ResNet
from vilam_viz.models.streaming import StreamingAttention, StreamResult

__all__ = [
    "PAPER_PRESET",
    "SMALL_PRESET",
    "AttentionMaps",
    "LoadReport",
    "ResNet",
    "StreamResult",
    "StreamingAttention",
    "StudentConfig",
    "VanpConfig",
    "VanpModel",
    "VanpPreset",
    "VilamStudent",
    "build_model",
    "load_checkpoint",
    "load_model",
    "load_preset",
    "load_student",
    "load_teacher",
    "load_vanp_checkpoint",
    "make_student",
    "native_map_size",
    "normalize_maps",
    "save_checkpoint",
    "upsample_map",
]
