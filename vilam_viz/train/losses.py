"""ViLAM's attention-distillation loss (torch): L = (1 − λ)·L_s(A_vilam, A_pretrained) +
λ·L_s(A_vilam, A_vlm)."""

# ViLAM's attention-distillation loss (torch): L = (1 − λ)·L_s(A_vilam, A_pretrained) +
# λ·L_s(A_vilam, A_vlm).
#
# The paper names L_s "SSIM" but defines it as the cosine similarity of the flattened maps, so the
# default is L_s = 1 − cos; a true SSIM (Wang et al. 2004, the definition `metrics.attention.ssim`
# uses: Gaussian window σ = 1.5 with 11 taps, symmetric borders, C1 = (0.01 L)², C2 = (0.03 L)²) is
# the option `similarity: ssim`, giving L_s = 1 − SSIM. The metrics module is numpy; these are its
# differentiable torch twins (tests check they agree).

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from vilam_viz.errors import TrainError

Similarity = Literal["cosine", "ssim"]


def cosine_similarity(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Cosine similarity of flattened maps, (B, h, w) × (B, h, w) -> (B,).

    An all-zero map (A_vlm of an empty scene) has no direction: its cosine with anything is 0
    and its gradient 0, so such a sample pulls only toward the other target. Two all-zero maps
    count as 1, as in `metrics.attention.attention_cosine`.
    """
    x, y = a.flatten(1), b.flatten(1)  # (B, h*w)
    nx, ny = x.norm(dim=1), y.norm(dim=1)
    cos = (x * y).sum(1) / (nx * ny).clamp_min(eps)
    both_zero = (nx == 0) & (ny == 0)
    return torch.where(both_zero, torch.ones_like(cos), cos)


def _gaussian_kernel(sigma: float, truncate: float = 3.5) -> torch.Tensor:
    radius = int(truncate * sigma + 0.5)
    x = torch.arange(-radius, radius + 1, dtype=torch.float64)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def _symmetric_index(n: int, r: int) -> torch.Tensor:
    """Indices that extend a length-n axis by r each side with numpy's 'symmetric' mode (edge
    repeated, mirrored again when r > n): what `metrics.attention.gaussian_filter` pads with."""
    return torch.from_numpy(np.pad(np.arange(n), r, mode="symmetric"))


def gaussian_blur(maps: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (B, h, w) maps with symmetric borders (any map size)."""
    k = _gaussian_kernel(sigma).to(maps.dtype)
    r = len(k) // 2
    out = maps
    for dim in (1, 2):
        idx = _symmetric_index(out.shape[dim], r)
        padded = out.index_select(dim, idx)  # (B, h + 2r, w) then (B, h, w + 2r)
        windows = padded.unfold(dim, len(k), 1)  # (..., len(k)) sliding windows along dim
        out = windows @ k
    return out


def ssim(
    a: torch.Tensor,
    b: torch.Tensor,
    *,
    sigma: float = 1.5,
    data_range: float = 1.0,
    k1: float = 0.01,
    k2: float = 0.03,
) -> torch.Tensor:
    """Mean SSIM of each pair of (B, h, w) maps -> (B,), as `metrics.attention.ssim` defines it."""
    c1, c2 = (k1 * data_range) ** 2, (k2 * data_range) ** 2
    mx, my = gaussian_blur(a, sigma), gaussian_blur(b, sigma)
    sxx = gaussian_blur(a * a, sigma) - mx * mx
    syy = gaussian_blur(b * b, sigma) - my * my
    sxy = gaussian_blur(a * b, sigma) - mx * my
    num = (2 * mx * my + c1) * (2 * sxy + c2)
    den = (mx * mx + my * my + c1) * (sxx + syy + c2)
    return (num / den).flatten(1).mean(1)


def similarity_loss(
    a: torch.Tensor, b: torch.Tensor, kind: Similarity = "cosine", *, ssim_sigma: float = 1.5
) -> torch.Tensor:
    """L_s per sample, (B, h, w) × (B, h, w) -> (B,): 1 − cos (default) or 1 − SSIM."""
    if a.shape != b.shape:
        raise TrainError(f"attention maps differ in shape: {tuple(a.shape)} vs {tuple(b.shape)}")
    if kind == "cosine":
        return 1.0 - cosine_similarity(a, b)
    if kind == "ssim":
        return 1.0 - ssim(a, b, sigma=ssim_sigma)
    raise TrainError(f"unknown similarity {kind!r}; choose 'cosine' or 'ssim'")


@dataclass(frozen=True)
class DistillLoss:
    """The loss and its two terms, each a batch mean (scalar tensors)."""

    total: torch.Tensor
    teacher: torch.Tensor  # L_s(A_vilam, A_pretrained)
    vlm: torch.Tensor  # L_s(A_vilam, A_vlm)


def distillation_loss(
    a_vilam: torch.Tensor,
    a_pretrained: torch.Tensor,
    a_vlm: torch.Tensor,
    lambda_vlm: float,
    kind: Similarity = "cosine",
    *,
    ssim_sigma: float = 1.5,
) -> DistillLoss:
    """The paper's L = (1 − λ)·L_s(A_vilam, A_pretrained) + λ·L_s(A_vilam, A_vlm), batch mean."""
    if not 0.0 <= lambda_vlm <= 1.0:
        raise TrainError(f"lambda_vlm must be in [0, 1], got {lambda_vlm}")
    teacher = similarity_loss(a_vilam, a_pretrained, kind, ssim_sigma=ssim_sigma).mean()
    vlm = similarity_loss(a_vilam, a_vlm, kind, ssim_sigma=ssim_sigma).mean()
    return DistillLoss((1.0 - lambda_vlm) * teacher + lambda_vlm * vlm, teacher, vlm)
