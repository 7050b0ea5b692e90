"""ViLAM's student: a frozen copy of the VANP teacher with LoRA adapters (via peft for training;
merged into plain weights without peft for inference, `merged_student`)."""

# peft (0.22) wraps plain `nn.Conv2d`, `nn.Linear` and `nn.MultiheadAttention` cleanly, merges and
# unmerges, and starts with B = 0, so the student's maps equal the teacher's until trained. Its one
# trap, torch's fused Transformer fast path bypassing adapters in eval mode, is avoided by
# `modeling_vanp.EncoderLayer`. peft is imported lazily (it pulls in transformers, ~2-4 s). Its
# LoRA on `nn.MultiheadAttention` merges the adapter into the frozen weights for every forward and
# subtracts it again afterwards, which in float32 is not exact: (W + ΔW) − ΔW moved the frozen
# weights by about an ulp per call, so they drifted during training and a run resumed from its
# adapters (on the exact base) left the uninterrupted one. `_pin_frozen_attention` puts the exact
# base back after each call.
# Inference does not import peft at all: `merged_student` reads saved adapters and folds them into
# the weights in plain torch with peft's own formulas (W + (alpha / r) * B @ A per adapted layer;
# see `lora_delta`), so a worker's stack is ready without that import.
#
# Adapters are saved apart from the base (`adapters.safetensors` + `adapter_config.yaml`, bound to
# the base by a fingerprint) or merged into a plain VanpModel checkpoint.

from __future__ import annotations

import copy
import fnmatch
import hashlib
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F
import yaml
from torch import nn

from vilam_viz.config import atomic_write_files, safe_load, validate_config
from vilam_viz.errors import ConfigError, ModelError
from vilam_viz.models.checkpoint import check_state_dict, read_safetensors, save_checkpoint
from vilam_viz.models.configuration_vanp import StudentConfig, VanpConfig, VanpPreset
from vilam_viz.models.modeling_vanp import AttentionMaps, VanpModel

if TYPE_CHECKING:
    from peft import PeftModel

ADAPTER_FORMAT = "vilam-viz/vilam-adapters"
ADAPTERS_NAME = "adapters.safetensors"
ADAPTER_CONFIG_NAME = "adapter_config.yaml"


class TeacherMismatchError(ModelError):
    """A student's adapters were trained over another teacher (its base fingerprint differs)."""


def lora_target_names(model: VanpModel, config: StudentConfig) -> list[str]:
    """Full module names that get adapters: backbone Conv2d and history-Transformer
    MultiheadAttention/Linear matching the config's fnmatch patterns (never the action encoder)."""
    names: list[str] = []
    for patterns, prefix, root, kinds in (
        (config.backbone_targets, "visual_encoder", model.visual_encoder, (nn.Conv2d,)),
        (
            config.transformer_targets,
            "transformer_encoder",
            model.transformer_encoder,
            (nn.MultiheadAttention, nn.Linear),
        ),
    ):
        inside_mha = {
            f"{n}.{c}"
            for n, m in root.named_modules()
            if isinstance(m, nn.MultiheadAttention)
            for c, _ in m.named_modules()
            if c
        }  # MHA's out_proj is not called as a module: an adapter there would be ignored
        candidates = [
            n for n, m in root.named_modules() if isinstance(m, kinds) and n not in inside_mha
        ]
        for pat in patterns:
            hits = [n for n in candidates if fnmatch.fnmatchcase(n, pat)]
            if not hits:
                raise ModelError(
                    f"student {prefix} target {pat!r} matches no module; e.g. {candidates[:4]!r}"
                )
        names.extend(
            f"{prefix}.{n}" for n in candidates if any(fnmatch.fnmatchcase(n, p) for p in patterns)
        )
    return names


def fingerprint(model: nn.Module) -> str:
    """sha256 over the model's state dict (keys, shapes, float32 values): binds adapters to a base."""
    h = hashlib.sha256()
    for key, value in model.state_dict().items():
        t = value.detach().cpu()
        h.update(key.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update((t.float() if t.is_floating_point() else t).contiguous().numpy().tobytes())
    return h.hexdigest()


def student_model_config(teacher: VanpConfig, student: StudentConfig) -> VanpConfig:
    """The student's model config: the teacher's with the student's overrides (map kind,
    history mode, motion map grid, detail layer) where it sets them."""
    overrides = {
        k: v
        for k, v in (
            ("attention", student.attention),
            ("use_history", student.use_history),
            ("motion_upscale", student.motion_upscale),
            ("detail_layer", student.detail_layer),
        )
        if v is not None
    }
    return teacher.model_copy(update=overrides) if overrides else teacher


PINNED_IN = "_vilam_frozen_in_proj"
PINNED_OUT = "_vilam_frozen_out_proj"


def _restore_frozen(module: Any, _args: Any, _output: Any) -> None:
    """Forward hook: the exact frozen weights back into a LoRA attention layer after its call
    (the autograd graph keeps the merged copy it used, so gradients are unchanged)."""
    base = module.get_base_layer()
    with torch.no_grad():
        base.in_proj_weight.copy_(getattr(module, PINNED_IN))
        base.out_proj.get_base_layer().weight.copy_(getattr(module, PINNED_OUT))


def _pin_frozen_attention(model: nn.Module) -> None:
    """Keep the frozen weights of every peft LoRA `MultiheadAttention` bit-exact.

    peft's layer merges ΔW into `in_proj_weight` / `out_proj.weight` for each forward and
    unmerges after it; `(W + ΔW) − ΔW` rounds, so without this the frozen base drifts by about
    an ulp per call (measured: 1.5e-8 after one epoch of the tests' tiny run). The exact
    weights are kept as non-persistent buffers (they follow `.to()`, stay out of state dicts)
    and copied back by a forward hook that runs even when the call raises."""
    from peft.tuners.lora.layer import MultiheadAttention as LoraAttention

    for m in model.modules():
        if isinstance(m, LoraAttention):
            base: Any = m.get_base_layer()
            m.register_buffer(PINNED_IN, base.in_proj_weight.detach().clone(), persistent=False)
            m.register_buffer(
                PINNED_OUT,
                base.out_proj.get_base_layer().weight.detach().clone(),
                persistent=False,
            )
            m.register_forward_hook(_restore_frozen, always_call=True)


def student_base(teacher: VanpModel, config: StudentConfig) -> tuple[VanpModel, list[str]]:
    """The student's frozen base before adapters (a copy of `teacher` with the student's map kind,
    history mode, motion head and detail head) and the heads it trains whole (peft's
    `modules_to_save`)."""
    base = copy.deepcopy(teacher)
    base.requires_grad_(False)
    # the student's own map kind / history mode / map grid (its weights stay the teacher's)
    base.cfg = student_model_config(base.cfg, config)
    new_heads = ["map_head"] if config.train_map_head else []
    if base.cfg.attention == "motion":  # the spatial history path: a new head, trained whole
        if base.motion_head is None:
            base.add_motion_head()
        elif base.motion_head.upscale != base.cfg.motion_upscale:
            raise ModelError(
                f"the teacher's motion head is on a {base.motion_head.upscale}x grid, the "
                f"student asks for motion_upscale={base.cfg.motion_upscale}"
            )
        new_heads.append("motion_head")
    if base.cfg.detail_layer is not None:  # the opt-in layer3 read-out: a new head, trained whole
        if base.cfg.attention != "motion":
            raise ModelError(
                f"student detail_layer {base.cfg.detail_layer!r} needs attention 'motion' (the "
                f"student's map is {base.cfg.attention!r}; set student.attention=motion)"
            )
        if base.detail_head is None:
            base.add_detail_head()
        new_heads.append("detail_head")
    return base, new_heads


class VilamStudent(nn.Module):
    """LoRA-adapted copy of a VanpModel; only adapters (and `map_head` if configured, the
    `motion_head` of an `attention: motion` student and its `detail_head` if it has one) train."""

    def __init__(self, teacher: VanpModel, config: StudentConfig | None = None) -> None:
        super().__init__()
        from peft import LoraConfig, get_peft_model

        self.student_config = config or StudentConfig()
        self.base_fingerprint = fingerprint(teacher)
        base, new_heads = student_base(teacher, self.student_config)
        targets = lora_target_names(base, self.student_config)
        lora = LoraConfig(
            r=self.student_config.rank,
            lora_alpha=self.student_config.alpha,  # type: ignore[arg-type]
            lora_dropout=self.student_config.dropout,
            # a full-match regex: a plain name list would also match by suffix (action_encoder)
            target_modules="^(" + "|".join(re.escape(n) for n in targets) + ")$",
            modules_to_save=new_heads or None,
            init_lora_weights=True,
        )
        self.peft: PeftModel = get_peft_model(base, lora)
        _pin_frozen_attention(self.peft)
        self.target_names = targets

    @property
    def model(self) -> VanpModel:
        """The adapted VanpModel (its adapted layers are peft wrappers)."""
        inner = self.peft.base_model.model
        assert isinstance(inner, VanpModel)
        return inner

    @property
    def cfg(self) -> VanpConfig:
        """The architecture config (the teacher's)."""
        return self.model.cfg

    def train(self, mode: bool = True) -> VilamStudent:
        """Train mode for adapters and dropout; frozen BatchNorm layers stay in eval mode so the
        teacher's running statistics are never updated (they are part of the frozen base)."""
        super().train(mode)
        for m in self.model.modules():
            if isinstance(m, nn.modules.batchnorm._BatchNorm) and not any(
                p.requires_grad for p in m.parameters()
            ):
                m.eval()
        return self

    def trainable_parameters(self) -> dict[str, nn.Parameter]:
        """The parameters training updates (the LoRA adapters), by name."""
        return {n: p for n, p in self.named_parameters() if p.requires_grad}

    def attention_maps(self, frames: torch.Tensor) -> AttentionMaps:
        """The student's attention maps for (B, n, 3, H, W) frames."""
        return self.model.attention_maps(frames)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """The adapted model's output for (B, n, 3, H, W) frames."""
        return self.model(frames)

    def adapter_state_dict(self) -> dict[str, torch.Tensor]:
        """Only the adapter (and new-head) tensors, keyed as peft saves them."""
        from peft import get_peft_model_state_dict

        return {
            k: v.detach().cpu().contiguous().clone()
            for k, v in get_peft_model_state_dict(self.peft).items()
        }

    def save_adapters(self, out_dir: Path) -> Path:
        """Write adapters.safetensors + adapter_config.yaml (student and model config) atomically."""
        from safetensors.torch import save

        out_dir = Path(out_dir)
        meta = {"format": ADAPTER_FORMAT, "base_fingerprint": self.base_fingerprint}
        cfg = {
            "student": self.student_config.model_dump(mode="json"),
            "model": self.cfg.model_dump(mode="json"),
            "base_fingerprint": self.base_fingerprint,
        }
        atomic_write_files(
            out_dir,
            {
                ADAPTERS_NAME: save(self.adapter_state_dict(), metadata=meta),
                ADAPTER_CONFIG_NAME: yaml.safe_dump(cfg, sort_keys=False).encode(),
            },
        )
        return out_dir

    def merged(self) -> VanpModel:
        """A plain VanpModel with the adapters folded into the weights (for deployment)."""
        merged = copy.deepcopy(self.peft).merge_and_unload()
        assert isinstance(merged, VanpModel)
        merged.requires_grad_(False)
        return merged.eval()

    def save_merged(self, out_dir: Path, preset: VanpPreset | None = None) -> Path:
        """Save the merged student as an ordinary project checkpoint."""
        return save_checkpoint(
            self.merged(), out_dir, preset=preset, metadata={"source": "vilam-student-merged"}
        )


def read_adapters(
    adapters: Path,
) -> tuple[StudentConfig, dict[str, torch.Tensor], dict[str, str]]:
    """The student config, tensors (keyed as peft saves them) and metadata of a directory written
    by `save_adapters`; ModelError naming the file for anything unreadable or foreign."""
    adapters = Path(adapters)
    cfg_path = adapters / ADAPTER_CONFIG_NAME
    try:
        raw: Any = safe_load(cfg_path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise ModelError(f"{cfg_path}: unreadable adapter config ({err})") from err
    if not isinstance(raw, dict) or "student" not in raw:
        raise ModelError(f"{cfg_path}: not an adapter config (no 'student' section)")
    try:
        student_cfg = validate_config(StudentConfig, raw["student"], str(cfg_path))
    except ConfigError as err:
        raise ModelError(str(err)) from err
    tensors, meta = read_safetensors(adapters / ADAPTERS_NAME)
    if meta.get("format") != ADAPTER_FORMAT:
        raise ModelError(f"{adapters / ADAPTERS_NAME}: not a {ADAPTER_FORMAT} file")
    return student_cfg, tensors, meta


def _check_base(adapters: Path, meta: dict[str, str], base_fingerprint: str) -> None:
    stored = meta.get("base_fingerprint", "")
    if stored != base_fingerprint:
        raise TeacherMismatchError(
            f"{adapters}: adapters were trained on base {stored[:12]}, this teacher is "
            f"{base_fingerprint[:12]}"
        )


def load_student(
    teacher: VanpModel, adapters: Path, *, allow_base_mismatch: bool = False
) -> VilamStudent:
    """Rebuild a student from `teacher` and a directory written by `save_adapters` (with peft:
    for training; `merged_student` gives the same merged model for inference without it)."""
    adapters = Path(adapters)
    student_cfg, tensors, meta = read_adapters(adapters)
    student = VilamStudent(teacher, student_cfg)
    if not allow_base_mismatch:
        _check_base(adapters, meta, student.base_fingerprint)
    from peft import set_peft_model_state_dict

    check_state_dict(student.adapter_state_dict(), tensors, str(adapters / ADAPTERS_NAME))
    set_peft_model_state_dict(student.peft, tensors)
    return student


# -- inference without peft --------------------------------------------------------------------

PEFT_PREFIX = "base_model.model."  # peft's key prefix in a saved adapter state dict


def lora_delta(
    weight: torch.Tensor, a: torch.Tensor, b: torch.Tensor, scale: float
) -> torch.Tensor:
    """The weight change of one LoRA adapter, `scale * B @ A`, shaped like `weight`: peft 0.22's
    `get_delta_weight` for Linear (and MultiheadAttention's in_proj) and groups-1 Conv2d, the
    same operations in the same order, so the merged weights are peft's to the bit."""
    if weight.dim() == 2:
        delta = b @ a
    elif weight.shape[2:] == (1, 1):
        delta = (b.squeeze(3).squeeze(2) @ a.squeeze(3).squeeze(2)).unsqueeze(2).unsqueeze(3)
    else:
        delta = F.conv2d(a.transpose(0, 1), b).transpose(0, 1)
    return delta.mul_(scale)


def _adapted_weights(base: VanpModel, name: str) -> list[tuple[str, torch.Tensor]]:
    """(peft key stem, weight) of each adapter of the module `name`: one for Conv2d and Linear,
    two for MultiheadAttention (its in_proj, and its out_proj nested as peft wraps it)."""
    module = base.get_submodule(name)
    if isinstance(module, nn.MultiheadAttention):
        if module.in_proj_weight is None:
            raise ModelError(f"{name}: LoRA on a MultiheadAttention with separate q/k/v weights")
        return [
            (f"{PEFT_PREFIX}{name}", module.in_proj_weight),
            (f"{PEFT_PREFIX}{name}.base_layer.out_proj", module.out_proj.weight),
        ]
    if isinstance(module, nn.Conv2d) and module.groups != 1:
        raise ModelError(f"{name}: LoRA on a grouped convolution is not supported")
    assert isinstance(module, nn.Conv2d | nn.Linear)
    return [(f"{PEFT_PREFIX}{name}", module.weight)]


def merged_student(
    teacher: VanpModel, adapters: Path, *, allow_base_mismatch: bool = False
) -> VanpModel:
    """The student saved in `adapters` merged into a plain VanpModel (eval mode, frozen), equal to
    `load_student(teacher, adapters).merged()` without importing peft or transformers."""
    # peft's merge is one formula per adapted layer (`lora_delta`); importing peft costs 3-5 s
    # of a worker's start-up (it pulls in transformers), so inference does the formula itself.
    adapters = Path(adapters)
    student_cfg, tensors, meta = read_adapters(adapters)
    if not allow_base_mismatch:
        _check_base(adapters, meta, fingerprint(teacher))
    base, new_heads = student_base(teacher, student_cfg)
    r = student_cfg.rank
    weights: dict[str, torch.Tensor] = {}
    expected: dict[str, torch.Tensor] = {}
    for name in lora_target_names(base, student_cfg):
        for stem, w in _adapted_weights(base, name):
            weights[stem] = w
            kernel = tuple(w.shape[2:])
            expected[f"{stem}.lora_A.weight"] = torch.empty((r, w.shape[1], *kernel), device="meta")
            expected[f"{stem}.lora_B.weight"] = torch.empty(
                (w.shape[0], r, *(1,) * len(kernel)), device="meta"
            )
    for head in new_heads:
        for key, value in base.get_submodule(head).state_dict().items():
            expected[f"{PEFT_PREFIX}{head}.{key}"] = value
    check_state_dict(expected, tensors, str(adapters / ADAPTERS_NAME))
    scale = student_cfg.alpha / r  # peft's scaling without rsLoRA (LoraConfig's default)
    with torch.no_grad():
        for stem, w in weights.items():
            a, b = tensors[f"{stem}.lora_A.weight"], tensors[f"{stem}.lora_B.weight"]
            w.add_(lora_delta(w, a.to(w.dtype), b.to(w.dtype), scale))
        for head in new_heads:
            prefix = f"{PEFT_PREFIX}{head}."
            state = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
            base.get_submodule(head).load_state_dict(state, strict=True)
    base.requires_grad_(False)
    return base.eval()
