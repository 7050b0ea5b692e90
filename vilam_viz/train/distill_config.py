"""Configuration of ViLAM distillation: the student's adapters and the training run (one preset)."""

# A preset (`configs/models/vilam_*.yaml`) holds `student` (LoRA and the student's map, as
# `models.StudentConfig`), `distill` (loss, optimiser, schedule, split, data) and optionally `model`
# (the architecture, needed only for a VANP `.pth` teacher; project checkpoints carry their own).
# The paper gives λ, the LoRA rank and targets, and the schedule no values: the method section of
# docs/distillation.md says what was chosen and why.

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from vilam_viz.config import CONFIGS_DIR, StrictModel
from vilam_viz.models.configuration_vanp import StudentConfig, VanpConfig

SMALL_PRESET = CONFIGS_DIR / "models" / "vilam_small.yaml"
NO_HISTORY_PRESET = CONFIGS_DIR / "models" / "vilam_no_history.yaml"
PAPER_PRESET = CONFIGS_DIR / "models" / "vilam_paper.yaml"


class DistillConfig(StrictModel):
    """The distillation run: L = (1 − λ)·L_s(A_vilam, A_pretrained) + λ·L_s(A_vilam, A_vlm)."""

    lambda_vlm: float = Field(
        0.5, ge=0.0, le=1.0, description="λ: weight of the VLM term (1 − λ weighs the teacher's)."
    )
    similarity: Literal["cosine", "ssim"] = Field(
        "cosine",
        description="L_s: 'cosine' = 1 − cos of the flattened maps (the paper's definition); 'ssim' = 1 − SSIM.",
    )
    ssim_sigma: float = Field(
        1.5, gt=0.0, description="Gaussian window σ of the SSIM option (Wang et al.: 1.5)."
    )
    epochs: int = Field(10, ge=1, description="Training epochs.")
    batch_size: int = Field(32, ge=1, description="Samples per optimiser step.")
    lr: float = Field(1e-3, gt=0.0, description="AdamW peak learning rate.")
    betas: tuple[float, float] = Field((0.9, 0.999), description="AdamW betas.")
    eps: float = Field(1e-8, gt=0.0, description="AdamW eps.")
    weight_decay: float = Field(0.01, ge=0.0, description="AdamW weight decay.")
    grad_clip: float = Field(1.0, ge=0.0, description="Gradient-norm clip (0 = off).")
    schedule: Literal["cosine", "constant"] = Field(
        "cosine",
        description="Learning-rate schedule after warm-up: cosine decay to 0 over the run, or constant.",
    )
    warmup_steps: int = Field(
        10, ge=0, description="Linear warm-up steps from 0 to the peak learning rate."
    )
    val_fraction: float = Field(
        0.25,
        ge=0.0,
        lt=1.0,
        description="Share of recordings held out for validation (at least one when > 0 and there are >= 2).",
    )
    val_recordings: list[str] = Field(
        default_factory=list,
        description="Held-out recordings by recording id or file name (overrides val_fraction).",
    )
    annotation_model: str | None = Field(
        None,
        description="Use annotations of this model only (e.g. oracle-gt-v1, gpt-4o); None = the only one present.",
    )
    prompt_version: str | None = Field(
        None, description="Use annotations of this prompt version only; None = the only one."
    )
    vlm_config: Path | None = Field(
        None,
        description="VLM config the annotations were made with (frontier geometry, map smoothing); None = the <annotations>.config.yaml that `vilam-viz annotate` writes, else configs/vlm/oracle.yaml.",
    )
    cache_frozen: bool = Field(
        True,
        description="Precompute what is frozen once (teacher maps; the student's ResNet stages before its first adapter); False runs the whole student on images every step.",
    )
    threads: int | None = Field(
        None,
        ge=1,
        description="torch CPU threads while training (None = torch's default); on a shared machine 1 can be far faster than 2 (benchmarks/distill.py).",
    )
    keep_checkpoints: int = Field(
        2, ge=1, description="Epoch checkpoints kept in the run directory (older ones deleted)."
    )
    seed: int = Field(0, description="Seed for the split, sample order and dropout.")


class DistillPreset(StrictModel):
    """Root of `configs/models/vilam_*.yaml`."""

    model: VanpConfig | None = Field(
        None,
        description="Teacher architecture; needed only for a VANP .pth (project checkpoints carry their config).",
    )
    student: StudentConfig = Field(default_factory=StudentConfig)
    distill: DistillConfig = Field(default_factory=DistillConfig)
