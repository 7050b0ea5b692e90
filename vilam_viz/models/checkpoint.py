"""Checkpoint I/O: VANP's own `.pth` dicts (read safely) and the project's safetensors +
config.yaml."""

# VANP saves `torch.save(dict)` with `visual_encoder`, `transformer_encoder`, `img_compressor`,
# `action_encoder`, `action_compressor` state dicts plus bookkeeping (losses as numpy floats,
# optimizer state, the downstream `e2e_model`). It does not save the history encoder's CLS token,
# register tokens or positional encoding; the loader reports what it had to initialise. Foreign
# files are read with `torch.load(weights_only=True)` and a small numpy allow-list, never by
# unpickling arbitrary objects.

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from vilam_viz.config import atomic_write_files, safe_load, validate_config
from vilam_viz.errors import ConfigError, ModelError
from vilam_viz.models.configuration_vanp import VanpConfig, VanpPreset
from vilam_viz.models.modeling_vanp import VanpModel

log = logging.getLogger(__name__)

FORMAT = "vilam-viz/vanp"
FORMAT_VERSION = "1"
WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.yaml"

# VANP checkpoint groups -> our submodule names (identical by design); the first is required.
VANP_GROUPS = (
    "visual_encoder",
    "img_compressor",
    "transformer_encoder",
    "action_encoder",
    "action_compressor",
)
# parameters reported per group rather than per key when a checkpoint lacks them
_GROUPED = ("projector", "map_head", "action_encoder", "action_compressor")


@dataclass
class LoadReport:
    """What a loader restored, initialised itself, and ignored (logged, and shown by the CLI)."""

    source: Path
    kind: str  # "vanp-pth" or "safetensors"
    loaded: list[str] = field(default_factory=list)
    initialised: dict[str, str] = field(default_factory=dict)
    ignored: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """What was loaded from where, in one line."""
        parts = [f"{self.source}: {self.kind}, loaded {', '.join(self.loaded) or 'nothing'}"]
        if self.initialised:
            parts.append(
                "initialised here: " + "; ".join(f"{k} ({v})" for k, v in self.initialised.items())
            )
        if self.ignored:
            parts.append("ignored: " + ", ".join(self.ignored))
        return ". ".join(parts)


def _numpy_safe_globals() -> list[Any]:
    """The numpy types VANP's pickled losses need, under both numpy 1.x and 2.x module paths."""
    multiarray = np._core.multiarray if hasattr(np, "_core") else np.core.multiarray  # type: ignore[attr-defined]
    allowed: list[Any] = [np.dtype, np.ndarray]
    for path in ("numpy.core.multiarray", "numpy._core.multiarray"):
        allowed.append((multiarray.scalar, f"{path}.scalar"))
        allowed.append((multiarray._reconstruct, f"{path}._reconstruct"))
    allowed.extend(getattr(np.dtypes, name) for name in dir(np.dtypes) if name.endswith("DType"))
    return allowed


def _short(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0] if text else ''}".rstrip(": ")


def read_pth(path: Path) -> dict[str, Any]:
    """Read a foreign `.pth` safely (`weights_only=True` + numpy allow-list) as a dict."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: checkpoint not found")
    try:
        with torch.serialization.safe_globals(_numpy_safe_globals()):
            obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # zip, pickle and allow-list errors all mean "not loadable safely"
        raise ModelError(f"{path}: not a readable torch checkpoint ({_short(err)})") from err
    if not isinstance(obj, dict):
        raise ModelError(f"{path}: expected a dict of state dicts, got {type(obj).__name__}")
    return obj


def check_state_dict(
    expected: Mapping[str, torch.Tensor], got: Mapping[str, Any], source: str
) -> None:
    """Raise ModelError for the first key (in model order) whose shape differs, then for
    missing or unexpected keys; messages name the key and both shapes."""
    for key, ref in expected.items():
        if key in got:
            value = got[key]
            if not isinstance(value, torch.Tensor):
                raise ModelError(f"{source}: {key} is a {type(value).__name__}, not a tensor")
            if tuple(value.shape) != tuple(ref.shape):
                raise ModelError(
                    f"{source}: {key} has shape {tuple(value.shape)} in the checkpoint but "
                    f"{tuple(ref.shape)} in the model config"
                )
    missing = [k for k in expected if k not in got]
    if missing:
        more = f" (+{len(missing) - 1} more)" if len(missing) > 1 else ""
        raise ModelError(f"{source}: missing {missing[0]}{more}")
    unexpected = [k for k in got if k not in expected]
    if unexpected:
        more = f" (+{len(unexpected) - 1} more)" if len(unexpected) > 1 else ""
        raise ModelError(f"{source}: unexpected key {unexpected[0]}{more}")


def _merge_vanp_groups(
    data: Mapping[str, Any], own: Mapping[str, torch.Tensor], source: str
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], list[str], bool]:
    """A VANP `.pth`'s groups in the model's key space: (merged, the model's expected keys of those
    groups, the groups found, whether a `fc.*` classifier was dropped)."""
    if "visual_encoder" not in data:
        raise ModelError(
            f"{source}: no 'visual_encoder' state dict; top-level keys are {sorted(data)[:12]!r}"
        )
    merged: dict[str, torch.Tensor] = {}
    expected: dict[str, torch.Tensor] = {}
    groups: list[str] = []
    dropped_fc = False
    for group in VANP_GROUPS:
        sd = data.get(group)
        if sd is None:
            continue
        if not isinstance(sd, Mapping):
            raise ModelError(f"{source}: {group!r} is a {type(sd).__name__}, not a state dict")
        for k, v in sd.items():
            if group == "visual_encoder" and k.startswith("fc."):
                dropped_fc = True  # a torchvision resnet's classifier; VANP replaces it by Identity
                continue
            merged[f"{group}.{k}"] = v
        expected.update({k: v for k, v in own.items() if k.startswith(group + ".")})
        groups.append(group)
    return merged, expected, groups, dropped_fc


def vanp_state_for_check(
    data: Mapping[str, Any], own: Mapping[str, torch.Tensor], source: str
) -> dict[str, torch.Tensor]:
    """A VANP `.pth`'s groups as one state dict in the model's key space (its `fc.*` classifier
    dropped), shape-checked against `own`; ModelError naming the first mismatch."""
    merged, expected, _, _ = _merge_vanp_groups(data, own, source)
    check_state_dict(expected, merged, source)
    return merged


def load_vanp_checkpoint(
    path: Path, config: VanpConfig | None = None
) -> tuple[VanpModel, LoadReport]:
    """Build a VanpModel (eval mode) from VANP's `.pth` (train_pretext.py `save()`),
    shape-checked against `config` (default: VANP's paper sizes)."""
    path = Path(path)
    data = read_pth(path)
    config = config or VanpConfig()
    model = VanpModel(config)
    own = model.state_dict()
    report = LoadReport(path, "vanp-pth")
    merged, expected, groups, dropped_fc = _merge_vanp_groups(data, own, str(path))
    if dropped_fc:
        report.ignored.append("visual_encoder.fc.* (classifier)")
    report.loaded.extend(groups)
    check_state_dict(expected, merged, str(path))
    e2e = data.get("e2e_model")
    cls = e2e.get("controller.ctx_token_emb") if isinstance(e2e, Mapping) else None
    if isinstance(cls, torch.Tensor) and tuple(cls.shape) == tuple(own["ctx_token_emb"].shape):
        merged["ctx_token_emb"] = cls  # VANP copies the pretext CLS token into its policy
        report.loaded.append("ctx_token_emb (from e2e_model.controller.ctx_token_emb)")
    model.load_state_dict(merged, strict=False)
    for key in own:
        if key not in merged:
            top = key.split(".")[0]
            how = (
                "zero, so the history map equals VANP's map"
                if top == "map_head"
                else f"random with seed {config.seed}, not in this checkpoint"
            )
            report.initialised.setdefault(top if top in _GROUPED else key, how)
    report.ignored.extend(
        k for k in sorted(data) if k not in VANP_GROUPS and isinstance(data[k], Mapping)
    )
    log.info(report.summary())
    return model.eval(), report


def preset_for(model: VanpModel, preset: VanpPreset | None = None) -> VanpPreset:
    """The preset to store beside a model: `preset` with its model section set to the model's."""
    base = preset or VanpPreset()
    return base.model_copy(update={"model": model.cfg})


def save_checkpoint(
    model: VanpModel,
    out_dir: Path,
    *,
    preset: VanpPreset | None = None,
    metadata: Mapping[str, str] | None = None,
    dtype: torch.dtype | None = None,
) -> Path:
    """Write `model.safetensors` (+ `config.yaml`, the full preset) into `out_dir`, atomically.

    `dtype` (e.g. torch.float16) stores floating tensors smaller; loading casts them back.
    """
    from safetensors.torch import save

    out_dir = Path(out_dir)
    tensors: dict[str, torch.Tensor] = {}
    for key, value in model.state_dict().items():
        t = value.detach().cpu()
        if dtype is not None and t.is_floating_point():
            t = t.to(dtype)
        tensors[key] = t.contiguous().clone()  # safetensors refuses shared storage
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, **(metadata or {})}
    cfg = preset_for(model, preset)
    cfg_text = yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
    atomic_write_files(
        out_dir, {WEIGHTS_NAME: save(tensors, metadata=meta), CONFIG_NAME: cfg_text.encode()}
    )
    return out_dir


def _weights_and_config(path: Path) -> tuple[Path, Path]:
    path = Path(path)
    if path.is_dir():
        return path / WEIGHTS_NAME, path / CONFIG_NAME
    return path, path.with_name(CONFIG_NAME)


def read_checkpoint_preset(path: Path) -> VanpPreset:
    """The preset stored beside a project checkpoint (a dir or its `model.safetensors`)."""
    _, cfg_path = _weights_and_config(path)
    if not cfg_path.is_file():
        raise ModelError(f"{cfg_path}: checkpoint config not found")
    try:
        data = safe_load(cfg_path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ModelError(f"{cfg_path}: unreadable checkpoint config ({_short(err)})") from err
    if not isinstance(data, dict):
        raise ModelError(f"{cfg_path}: checkpoint config must be a mapping")
    try:
        return validate_config(VanpPreset, data, str(cfg_path))
    except ConfigError as err:
        raise ModelError(str(err)) from err


def read_safetensors(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and metadata of a safetensors file; unreadable files raise ModelError naming it."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: checkpoint not found")
    try:
        with safe_open(str(path), framework="pt") as fh:
            meta = dict(fh.metadata() or {})
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118 (safe_open API)
    except Exception as err:  # safetensors raises its own error types for every kind of damage
        raise ModelError(f"{path}: not a readable safetensors file ({_short(err)})") from err
    return tensors, meta


def load_checkpoint(path: Path, config: VanpConfig | None = None) -> tuple[VanpModel, LoadReport]:
    """Load a project checkpoint (a dir with model.safetensors + config.yaml, or the file), eval mode.

    With `config`, the weights are checked against it instead of the stored config.
    """
    weights, _ = _weights_and_config(path)
    tensors, meta = read_safetensors(weights)
    if meta.get("format") != FORMAT:
        raise ModelError(
            f"{weights}: not a {FORMAT} checkpoint (metadata format={meta.get('format')!r})"
        )
    cfg = config or read_checkpoint_preset(path).model
    model = VanpModel(cfg)
    own = model.state_dict()
    check_state_dict(own, tensors, str(weights))
    model.load_state_dict(tensors, strict=True)
    report = LoadReport(weights, "safetensors", loaded=sorted({k.split(".")[0] for k in tensors}))
    if "epoch" in meta:
        report.loaded.append(f"epoch {meta['epoch']}")
    return model.eval(), report


def load_model(path: Path, config: VanpConfig | None = None) -> tuple[VanpModel, LoadReport]:
    """Load any supported checkpoint: VANP `.pth`/`.pt`, or a project dir / `.safetensors`."""
    path = Path(path)
    if path.suffix in (".pth", ".pt", ".ckpt"):
        return load_vanp_checkpoint(path, config)
    if path.is_dir() or path.suffix == ".safetensors":
        return load_checkpoint(path, config)
    raise ModelError(
        f"{path}: unknown checkpoint kind; expected a VANP .pth/.pt, a .safetensors file or a "
        "checkpoint directory"
    )
