"""The distillation loss on hand-made maps: the paper's formula, what each λ pulls toward, SSIM."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vilam_viz.errors import TrainError
from vilam_viz.metrics.attention import attention_cosine
from vilam_viz.metrics.attention import ssim as numpy_ssim
from vilam_viz.train.losses import cosine_similarity, distillation_loss, similarity_loss, ssim


def _maps() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Three 4×4 maps (the paper configuration's native size): a student blob centre-left,
    a teacher blob at the top, a VLM target painting the lower-right frontier."""
    vilam = torch.zeros(2, 4, 4, dtype=torch.float64)
    vilam[0, 1:3, 0:2] = 1.0
    vilam[0, 3, 3] = 0.3
    vilam[1] = torch.linspace(0, 1, 16, dtype=torch.float64).view(4, 4)
    teacher = torch.zeros_like(vilam)
    teacher[:, 0, :] = 1.0
    teacher[:, 1, 1:3] = 0.5
    vlm = torch.zeros_like(vilam)
    vlm[:, 2:, 2:] = 0.8
    vlm[1, 2:, :2] = 0.2
    return vilam, teacher, vlm


def _formula(vilam, teacher, vlm, lam) -> float:
    """(1 − λ)·(1 − cos(A_vilam, A_pre)) + λ·(1 − cos(A_vilam, A_vlm)), batch mean, computed
    with the metrics module's numpy cosine (a second implementation)."""
    terms = [
        (1 - lam) * (1 - attention_cosine(a.numpy(), t.numpy()))
        + lam * (1 - attention_cosine(a.numpy(), v.numpy()))
        for a, t, v in zip(vilam, teacher, vlm, strict=True)
    ]
    return float(np.mean(terms))


@pytest.mark.parametrize("lam", [0.0, 0.3, 0.5, 1.0])
def test_loss_equals_the_papers_formula(lam: float) -> None:
    vilam, teacher, vlm = _maps()
    loss = distillation_loss(vilam, teacher, vlm, lam)
    assert loss.total.item() == pytest.approx(_formula(vilam, teacher, vlm, lam), abs=1e-12)
    assert loss.total.item() == pytest.approx(
        (1 - lam) * loss.teacher.item() + lam * loss.vlm.item(), abs=1e-12
    )
    # the hand-made maps disagree, so both terms are far from 0 and the formula is not trivial
    assert 0.2 < loss.teacher.item() < 1.0 and 0.2 < loss.vlm.item() < 1.0


def _grad(vilam, teacher, vlm, lam) -> torch.Tensor:
    a = vilam.clone().requires_grad_(True)
    distillation_loss(a, teacher, vlm, lam).total.backward()
    assert a.grad is not None
    return a.grad


def test_lambda_zero_pulls_only_toward_the_teacher() -> None:
    vilam, teacher, vlm = _maps()
    other_vlm = torch.rand_like(vlm)
    g = _grad(vilam, teacher, vlm, 0.0)
    assert g.abs().max() > 1e-3
    assert torch.equal(g, _grad(vilam, teacher, other_vlm, 0.0))  # A_vlm has no influence
    assert torch.allclose(g, _grad(vilam, teacher, teacher, 0.5))  # = the teacher term alone


def test_lambda_one_pulls_only_toward_the_vlm() -> None:
    vilam, teacher, vlm = _maps()
    g = _grad(vilam, teacher, vlm, 1.0)
    assert g.abs().max() > 1e-3
    assert torch.equal(g, _grad(vilam, torch.rand_like(teacher), vlm, 1.0))
    assert torch.allclose(g, _grad(vilam, vlm, vlm, 0.5))


@pytest.mark.parametrize(("lam", "toward"), [(0.0, "teacher"), (1.0, "vlm")])
def test_gradient_descent_moves_the_map_to_the_pulled_target(lam: float, toward: str) -> None:
    """Optimising a free map with λ = 0 (λ = 1) makes it the teacher's (the VLM's) in direction."""
    vilam, teacher, vlm = _maps()
    a = vilam.clone().requires_grad_(True)
    opt = torch.optim.SGD([a], lr=2.0)
    for _ in range(300):
        opt.zero_grad()
        distillation_loss(a, teacher, vlm, lam).total.backward()
        opt.step()
    target, other = (teacher, vlm) if toward == "teacher" else (vlm, teacher)
    cos_target = cosine_similarity(a.detach(), target)
    cos_before = cosine_similarity(vilam, target)
    print(f"λ={lam}: cos to {toward} {cos_before.tolist()} -> {cos_target.tolist()}")
    assert torch.all(cos_target > 0.999)
    assert torch.all(cosine_similarity(a.detach(), other) < 0.9)


def test_all_zero_vlm_map_gives_no_vlm_gradient() -> None:
    """An empty scene's A_vlm has no direction: its term is constant 1 and pulls nowhere."""
    vilam, teacher, _ = _maps()
    zero = torch.zeros_like(vilam)
    loss = distillation_loss(vilam, teacher, zero, 0.5)
    assert loss.vlm.item() == pytest.approx(1.0)
    assert torch.allclose(_grad(vilam, teacher, zero, 0.5), 0.5 * _grad(vilam, teacher, zero, 0.0))
    assert cosine_similarity(zero, zero).tolist() == [1.0, 1.0]  # as metrics.attention_cosine


def test_ssim_option_is_one_minus_the_metrics_ssim() -> None:
    rng = np.random.default_rng(3)
    for shape in [(4, 4), (7, 9), (3, 2)]:
        a, b = rng.random((2, *shape)), rng.random((2, *shape))
        got = similarity_loss(torch.from_numpy(a), torch.from_numpy(b), "ssim")
        want = [1 - numpy_ssim(x, y) for x, y in zip(a, b, strict=True)]
        assert got.tolist() == pytest.approx(want, abs=1e-12)
    vilam, teacher, vlm = _maps()
    loss = distillation_loss(vilam, teacher, vlm, 0.25, "ssim")
    assert loss.total.item() == pytest.approx(
        0.75 * (1 - ssim(vilam, teacher)).mean().item()
        + 0.25 * (1 - ssim(vilam, vlm)).mean().item()
    )
    assert ssim(vlm, vlm).tolist() == pytest.approx([1.0, 1.0])


def test_bad_arguments_are_train_errors() -> None:
    vilam, teacher, vlm = _maps()
    with pytest.raises(TrainError, match="lambda_vlm"):
        distillation_loss(vilam, teacher, vlm, 1.5)
    with pytest.raises(TrainError, match="shape"):
        distillation_loss(vilam, teacher[:, :3], vlm, 0.5)
