"""Attention maps from a ResNet's last stage: VANP's channel mean, normalisation, upsampling, hooks."""

# VANP (train_pretext.py) hooks `layer4[-1].relu`, upsamples the 2048-channel activation bicubically
# and takes the channel mean; it never normalises (matplotlib min-max scales the overlay). Here the
# mean is taken first (the mean commutes with the linear upsampling) and each map is min-max
# normalised to [0, 1], which is exactly what VANP's figures display.

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vilam_viz.errors import ModelError


def channel_mean_map(features: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over channels, optionally weighted per channel: (B, C, h, w) [, (B, C)] -> (B, h, w)."""
    if weights is not None:
        features = features * weights[:, :, None, None]  # (B, C, h, w)
    return features.mean(dim=1)


def normalize_maps(maps: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Min-max normalise each map to [0, 1] in float32; a constant map becomes all zeros."""
    maps = maps.float()
    flat = maps.flatten(1)  # (B, h*w)
    lo = flat.min(dim=1, keepdim=True).values
    span = flat.max(dim=1, keepdim=True).values - lo
    out = torch.where(span > eps, (flat - lo) / span.clamp_min(eps), torch.zeros_like(flat))
    return out.view_as(maps)


def upsample_map(
    attention: np.ndarray | torch.Tensor, size: tuple[int, int], mode: str = "bicubic"
) -> np.ndarray:
    """Upsample one h×w map to `size` = (H, W) as VANP does (bicubic), clipped to [0, 1], float32.

    Only for display and for the planner's projection lookup; models keep native resolution.
    """
    t = torch.as_tensor(np.asarray(attention) if isinstance(attention, np.ndarray) else attention)
    if t.ndim != 2:
        raise ModelError(f"upsample_map expects an h×w map, got shape {tuple(t.shape)}")
    if mode not in ("bicubic", "bilinear", "nearest"):
        raise ModelError(f"unknown upsampling mode {mode!r}; choose bicubic, bilinear or nearest")
    kwargs = {} if mode == "nearest" else {"align_corners": False}
    up = F.interpolate(t.float()[None, None], size=size, mode=mode, **kwargs)[0, 0]
    return up.clamp_(0.0, 1.0).cpu().numpy().astype(np.float32, copy=False)


@contextmanager
def capture_output(root: nn.Module, name: str) -> Iterator[dict[str, torch.Tensor]]:
    """Record the output of submodule `name` (e.g. "layer4.2.relu") while the block runs.

    A module applied several times (torchvision's shared ReLU) leaves its LAST application in
    `out["output"]`, as VANP's `get_activation` hook does.
    """
    try:
        module = root.get_submodule(name)
    except AttributeError as err:
        raise ModelError(f"no submodule {name!r} to hook") from err
    out: dict[str, torch.Tensor] = {}

    def hook(_m: nn.Module, _inp: tuple[torch.Tensor, ...], output: torch.Tensor) -> None:
        out["output"] = output.detach().clone()

    handle = module.register_forward_hook(hook)
    try:
        yield out
    finally:
        handle.remove()
