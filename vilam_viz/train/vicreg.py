"""VICReg loss (Bardes et al., ICLR 2022) exactly as VANP computes it (VANP/utils/loss.py)."""

# Invariance = MSE(z1, z2); variance = hinge on each dimension's std at 1 (sqrt(var + 1e-4)), summed
# over both branches; covariance = squared off-diagonal covariances / dim, summed over both
# branches. Terms are returned unweighted so training curves show each one.

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F


class VicregTerms(NamedTuple):
    """The weighted total and the three unweighted terms (scalars)."""

    total: torch.Tensor
    sim: torch.Tensor
    std: torch.Tensor
    cov: torch.Tensor


def off_diagonal(x: torch.Tensor) -> torch.Tensor:
    """The off-diagonal entries of a square matrix, flattened (VANP's `off_diagonal`)."""
    n, m = x.shape
    assert n == m
    return x.flatten()[:-1].view(n - 1, n + 1)[:, 1:].flatten()


def vicreg_loss(
    z1: torch.Tensor,
    z2: torch.Tensor,
    sim_coeff: float = 25.0,
    std_coeff: float = 0.5,
    cov_coeff: float = 25.0,
) -> VicregTerms:
    """VICReg between two (B, D) embeddings; B >= 2 (the variance needs a batch)."""
    sim = F.mse_loss(z1, z2)
    z1 = z1 - z1.mean(dim=0)
    z2 = z2 - z2.mean(dim=0)
    std1 = torch.sqrt(z1.var(dim=0) + 1e-4)
    std2 = torch.sqrt(z2.var(dim=0) + 1e-4)
    std = torch.mean(F.relu(1 - std1)) + torch.mean(F.relu(1 - std2))
    b, d = z1.shape
    cov1 = (z1.T @ z1) / (b - 1)
    cov2 = (z2.T @ z2) / (b - 1)
    cov = off_diagonal(cov1).pow(2).sum() / d + off_diagonal(cov2).pow(2).sum() / d
    total = sim_coeff * sim + std_coeff * std + cov_coeff * cov
    return VicregTerms(total, sim.detach(), std.detach(), cov.detach())
