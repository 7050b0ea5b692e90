"""Configuration of the VANP teacher, its LoRA student and VANP's pretext training (one preset)."""

# Defaults are VANP's published sizes (Nazeri et al., IROS 2024; github.com/mhnazeri/VANP,
# `conf/config_pretext.yaml` and `model/pretext_model.py`). A preset YAML (`configs/models/*.yaml`)
# holds three sections: `model`, `student` and `pretrain`; like LeRobot's policy configs, the
# training hyper-parameters travel with the model they train.

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, SerializerFunctionWrapHandler, model_serializer, model_validator

from vilam_viz.config import CONFIGS_DIR, StrictModel

PAPER_PRESET = CONFIGS_DIR / "models" / "vanp_paper.yaml"
SMALL_PRESET = CONFIGS_DIR / "models" / "vanp_small.yaml"

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

DETAIL_LAYER_HELP = (
    "The 'motion' map also reads this ResNet stage of the newest frame (layer3: 7×8 at 98×126) "
    "through a zero-initialised DetailHead, resampled bilinearly onto the motion map's grid and "
    "added before normalisation; opt-in, 'motion' students only (None = layer4 only)."
)


def _require_motion(detail_layer: str | None, attention: str | None) -> None:
    """A layer3 detail head adds to the motion map, so it needs attention 'motion' (None: a
    student that keeps its teacher's attention, checked when the two are combined)."""
    if detail_layer is not None and attention not in (None, "motion"):
        raise ValueError(
            f"detail_layer {detail_layer!r} needs attention 'motion' (got {attention!r})"
        )


def _omit_unset_detail(data: dict[str, Any], detail_layer: str | None) -> dict[str, Any]:
    """A dump without `detail_layer` while it is unset: configs, saved files and everything
    compared or hashed from them stay as they were before the field existed."""
    if detail_layer is None:
        data.pop("detail_layer", None)
    return data


class BackboneConfig(StrictModel):
    """The per-frame image encoder: a torchvision-layout ResNet without `fc`."""

    depth: Literal[18, 34, 50, 101, 152] = Field(
        50, description="ResNet depth (VANP: 50; 18/34 use basic blocks)."
    )
    width: int = Field(
        64,
        ge=4,
        description="Channels of the stem and layer1; later stages double it (64 = torchvision).",
    )
    zero_init_residual: bool = Field(
        True, description="Start every residual branch at zero (VANP builds resnet50 so)."
    )


class HistoryEncoderConfig(StrictModel):
    """VANP's visual-history Transformer: [CLS, n frame embeddings, registers] -> CLS."""

    nhead: int = Field(4, ge=1, description="Attention heads.")
    dim_feedforward: int = Field(1024, ge=1, description="Feed-forward width.")
    num_layers: int = Field(4, ge=1, description="Encoder layers (norm-first, GELU).")
    dropout: float = Field(0.4, ge=0.0, lt=1.0, description="Dropout in the encoder layers.")
    n_registers: int = Field(
        4, ge=0, description="Learned register tokens appended after the frames."
    )


class ActionEncoderConfig(StrictModel):
    """VANP's future-action Transformer (`model/autoencoder.py: Transformer`), pretext only."""

    d_model: int = Field(128, ge=1, description="Token width of the action encoder.")
    nhead: int = Field(4, ge=1, description="Attention heads.")
    dim_feedforward: int = Field(1024, ge=1, description="Feed-forward width (VANP's d_hid).")
    num_layers: int = Field(4, ge=1, description="Encoder layers.")
    dropout: float = Field(0.4, ge=0.0, lt=1.0, description="Dropout in the encoder layers.")
    n_registers: int = Field(4, ge=0, description="Register tokens.")
    pred_len: int = Field(20, ge=1, description="Future positions encoded (20 at 4 Hz = 5 s).")
    action_size: int = Field(
        2, ge=1, description="Values per future step (2 = xy in the robot frame)."
    )


class ProjectorConfig(StrictModel):
    """The VICReg projector shared by the history, goal-image and action branches."""

    hidden_dim: int = Field(1024, ge=1, description="Hidden width of the 3-layer projector.")
    out_dim: int = Field(1024, ge=1, description="Projection (embedding) width.")


class InferenceConfig(StrictModel):
    """How the model runs when producing maps (does not change the weights)."""

    precision: Literal["float32", "bfloat16", "int8", "auto"] = Field(
        "float32",
        description="Arithmetic for streaming inference: bfloat16 is faster on CPUs with native bf16 (AMX/AVX512-BF16) and changes maps by ~1e-2; int8 = the backbone quantized on calibration images (ONNX Runtime or OpenVINO), used only where its maps are within 0.02 / cosine 0.999 of float32, else float32; auto = int8 where the runtime runs it (onnxruntime or openvino, never torch), calibration frames are given (a replay: its recording's first 24 frames 0.25 s apart; an evaluation: the sample recording's) and that check passes, else bfloat16 on CPUs with native bf16, else float32 (the run's notes say which ran and the measured map difference; docs/models.md).",
    )
    channels_last: bool = Field(
        True, description="Run convolutions in channels-last memory format."
    )
    runtime: Literal["auto", "torch", "torch_compile", "onnxruntime", "openvino"] = Field(
        "torch",
        description="Runtime of the per-frame backbone pass: torch; torch_compile (needs a C compiler); onnxruntime or openvino (optional extras vilam-viz[onnx] / [openvino]); auto = the fastest installed (OpenVINO, then ONNX Runtime, then torch; docs/models.md).",
    )
    spinning: bool = Field(
        False,
        description="Let ONNX Runtime's threads spin-wait between operations (its own default); off, they sleep: on the shared 2-core machine spinning made the paper pair's frame 274 ms instead of 63 ms and starved whatever ran next (docs/models.md).",
    )
    frame_graph: bool = Field(
        True,
        description="With runtime onnxruntime or openvino (float32 or int8): a streamed frame (step) runs as one graph, backbone, history Transformer and maps in one call, instead of the backbone there and the heads in torch (docs/models.md); batched steps still run the backbone alone.",
    )


class VanpConfig(StrictModel):
    """The teacher network (and the architecture its student copies)."""

    type: Literal["vanp"] = Field("vanp", description="Model family (the factory's key).")
    image_height: int = Field(98, ge=16, description="Input height in pixels (VANP: 98).")
    image_width: int = Field(126, ge=16, description="Input width in pixels (VANP: 126).")
    mean: tuple[float, float, float] = Field(
        IMAGENET_MEAN, description="Per-channel normalisation mean (RGB)."
    )
    std: tuple[float, float, float] = Field(
        IMAGENET_STD, description="Per-channel normalisation std (RGB)."
    )
    obs_len: int = Field(6, ge=1, description="History frames n, newest included (VANP: 6).")
    history_rate_hz: float = Field(
        4.0,
        gt=0.0,
        description="Rate at which history frames are taken from the camera stream (VANP: 4 Hz).",
    )
    feature_size: int = Field(
        512, ge=1, description="Frame embedding width after the compressor (d_model)."
    )
    backbone: BackboneConfig = Field(default_factory=BackboneConfig)
    history: HistoryEncoderConfig = Field(default_factory=HistoryEncoderConfig)
    action: ActionEncoderConfig = Field(default_factory=ActionEncoderConfig)
    projector: ProjectorConfig = Field(default_factory=ProjectorConfig)
    attention: Literal["vanp", "history", "motion"] = Field(
        "vanp",
        description="Default map: 'vanp' = channel mean of layer4's output for the newest frame; 'history' = the same features weighted by channels from the history CLS; 'motion' = 'history' plus a residual from the newest frame's locations attending to all history frames' locations (students).",
    )
    motion_upscale: int = Field(
        1,
        ge=1,
        le=8,
        description="The 'motion' map's grid is layer4's times this (2: 8×8 at 98×126): the MotionHead reads each layer4 location out as an s×s block over the history map upsampled bilinearly (1 = layer4's grid).",
    )
    detail_layer: Literal["layer3"] | None = Field(None, description=DETAIL_LAYER_HELP)
    inference: InferenceConfig = Field(default_factory=InferenceConfig)
    use_history: bool = Field(
        True,
        description="False: the history encoder sees the newest frame n times instead of the past n frames (ViLAM's 'without image sequence' ablation; same weights).",
    )
    seed: int = Field(
        0,
        description="Seed for weight initialisation (and for parameters a VANP checkpoint lacks).",
    )

    @model_validator(mode="after")
    def _heads_divide(self) -> VanpConfig:
        if self.feature_size % self.history.nhead:
            raise ValueError(
                f"feature_size {self.feature_size} is not divisible by history.nhead {self.history.nhead}"
            )
        if self.action.d_model % self.action.nhead:
            raise ValueError(
                f"action.d_model {self.action.d_model} is not divisible by action.nhead {self.action.nhead}"
            )
        _require_motion(self.detail_layer, self.attention)
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        return _omit_unset_detail(handler(self), self.detail_layer)

    @property
    def image_size(self) -> tuple[int, int]:
        """(H, W) of the network input."""
        return (self.image_height, self.image_width)


class StudentConfig(StrictModel):
    """ViLAM's student: a copy of the teacher with LoRA adapters (the paper gives no rank or targets)."""

    rank: int = Field(8, ge=1, description="LoRA rank r.")
    alpha: float = Field(16.0, gt=0.0, description="LoRA scale numerator (update = alpha/r · B·A).")
    dropout: float = Field(
        0.05, ge=0.0, lt=1.0, description="Dropout on the adapter input while training."
    )
    backbone_targets: list[str] = Field(
        default_factory=lambda: ["layer4.*"],
        description="fnmatch patterns over the backbone's module names; every matching Conv2d gets an adapter ('*' = every convolution).",
    )
    transformer_targets: list[str] = Field(
        default_factory=lambda: ["layers.*.self_attn", "layers.*.linear1", "layers.*.linear2"],
        description="fnmatch patterns over the history Transformer's module names (MultiheadAttention or Linear).",
    )
    train_map_head: bool = Field(
        True,
        description="Also train the history-conditioned map's channel-weight head (the student's new head).",
    )
    attention: Literal["vanp", "history", "motion"] | None = Field(
        None,
        description="The student's default map (model.attention of the student); None = the teacher's.",
    )
    use_history: bool | None = Field(
        None,
        description="model.use_history of the student (False = current frame only, the 'without image sequence' ablation); None = the teacher's.",
    )
    motion_upscale: int | None = Field(
        None,
        ge=1,
        le=8,
        description="model.motion_upscale of a 'motion' student (its map's grid = layer4's times this); None = the teacher's.",
    )
    detail_layer: Literal["layer3"] | None = Field(
        None,
        description="model.detail_layer of a 'motion' student: layer3 adds a zero-initialised DetailHead on the newest frame's layer3 output (7×8 at 98×126) to the motion map, trained whole; None = the teacher's (none).",
    )

    @model_validator(mode="after")
    def _detail_needs_motion(self) -> StudentConfig:
        _require_motion(self.detail_layer, self.attention)
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        return _omit_unset_detail(handler(self), self.detail_layer)


class AugmentConfig(StrictModel):
    """Photometric and crop augmentation for pretraining (a lighter version of VANP's)."""

    enabled: bool = Field(
        True, description="Apply augmentation to past and goal frames while training."
    )
    brightness: float = Field(0.4, ge=0.0, description="Max relative brightness change.")
    contrast: float = Field(0.4, ge=0.0, description="Max relative contrast change.")
    grayscale_p: float = Field(0.2, ge=0.0, le=1.0, description="Probability of a grey frame.")
    max_shift: float = Field(
        0.08, ge=0.0, lt=0.5, description="Max random translation as a fraction of the image size."
    )


class PretrainConfig(StrictModel):
    """VANP's pretext task: VICReg between the history CLS and the goal image / future actions."""

    epochs: int = Field(200, ge=1, description="Training epochs (VANP: 200).")
    batch_size: int = Field(128, ge=2, description="Samples per step (VICReg needs >= 2).")
    lr: float = Field(5e-4, gt=0.0, description="AdamW learning rate.")
    betas: tuple[float, float] = Field((0.9, 0.999), description="AdamW betas.")
    eps: float = Field(1e-8, gt=0.0, description="AdamW eps.")
    weight_decay: float = Field(0.03, ge=0.0, description="AdamW weight decay.")
    grad_clip: float = Field(1.0, ge=0.0, description="Gradient-norm clip (0 = off).")
    goal_weight: float = Field(
        0.7,
        ge=0.0,
        le=1.0,
        description="Weight of VICReg(history, goal image); the action term gets 1 - this (VANP: 0.7 / 0.3).",
    )
    sim_coeff: float = Field(25.0, ge=0.0, description="VICReg invariance weight.")
    std_coeff: float = Field(0.5, ge=0.0, description="VICReg variance weight.")
    cov_coeff: float = Field(25.0, ge=0.0, description="VICReg covariance weight.")
    sample_rate_hz: float = Field(
        4.0, gt=0.0, description="Frames are taken from each recording at this rate (VANP: 4 Hz)."
    )
    goal_future_index: int = Field(
        12,
        ge=0,
        description="Goal image = future frame with this 0-based index (VANP: future_frames[12], 13 steps = 3.25 s after the newest frame).",
    )
    min_future_motion_m: float = Field(
        0.0,
        ge=0.0,
        description="Skip samples whose future path is shorter than this (VANP's advice: drop static sequences).",
    )
    freeze_backbone: bool = Field(
        False,
        description="Freeze the ResNet weights (VANP's published config does, so only its BN statistics move).",
    )
    augment: AugmentConfig = Field(default_factory=AugmentConfig)
    keep_checkpoints: int = Field(
        2, ge=1, description="Epoch checkpoints kept in the run directory (older ones are deleted)."
    )
    seed: int = Field(1372, description="Seed for sample order and augmentation (VANP: 1372).")


class VanpPreset(StrictModel):
    """Root of `configs/models/*.yaml`: the model, its student and its pretraining."""

    model: VanpConfig = Field(default_factory=VanpConfig)
    student: StudentConfig = Field(default_factory=StudentConfig)
    pretrain: PretrainConfig = Field(default_factory=PretrainConfig)
