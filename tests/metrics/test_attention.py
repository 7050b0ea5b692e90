"""Attention agreement: cosine, SSIM (checked by hand and by an independent loop), differences."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from vilam_viz.metrics.attention import (
    agreement,
    attention_cosine,
    difference_map,
    gaussian_filter,
    missed_attention,
    pairwise_agreement,
    ssim,
)

C1, C2 = 0.01**2, 0.03**2


def test_cosine_of_flattened_maps() -> None:
    a = np.array([[1.0, 0.0], [0.0, 0.0]])
    b = np.array([[1.0, 1.0], [0.0, 0.0]])
    assert attention_cosine(a, b) == pytest.approx(1 / np.sqrt(2))
    assert attention_cosine(a, 3 * a) == pytest.approx(1.0)
    assert attention_cosine(a, np.array([[0.0, 1.0], [0.0, 0.0]])) == 0.0
    assert attention_cosine(np.zeros((2, 2)), np.zeros((2, 2))) == 1.0
    assert attention_cosine(np.zeros((2, 2)), a) == 0.0


def test_ssim_of_constant_maps_by_hand() -> None:
    # constant maps: no variance, so SSIM reduces to the luminance term (2xy + C1) / (x² + y² + C1)
    a, b = np.full((6, 7), 0.2), np.full((6, 7), 0.7)
    want = (2 * 0.2 * 0.7 + C1) / (0.2**2 + 0.7**2 + C1)
    assert ssim(a, b) == pytest.approx(want, rel=1e-12)


def test_ssim_with_a_one_tap_window_by_hand() -> None:
    # σ small enough for a 1-tap kernel: local means are the pixels, local (co)variances are zero
    a = np.array([[0.0, 1.0], [0.5, 0.25]])
    b = np.array([[1.0, 1.0], [0.5, 0.75]])
    per_pixel = [
        (2 * x * y + C1) / (x * x + y * y + C1) for x, y in zip(a.ravel(), b.ravel(), strict=True)
    ]
    assert ssim(a, b, sigma=0.1) == pytest.approx(np.mean(per_pixel), rel=1e-12)


def _reflect(i: int, n: int) -> int:
    # symmetric reflection (… 1 0 | 0 1 … n-1 | n-1 n-2 …), applied until inside
    while i < 0 or i >= n:
        i = -i - 1 if i < 0 else 2 * n - i - 1
    return i


def _ssim_by_loops(a: np.ndarray, b: np.ndarray, sigma: float = 1.5) -> float:
    """Textbook SSIM, pixel by pixel with an explicit 11×11 Gaussian window (Wang et al. 2004)."""
    r = int(3.5 * sigma + 0.5)
    g = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    w2 = np.outer(g, g) / np.outer(g, g).sum()
    h, w = a.shape
    vals = []
    for i, j in itertools.product(range(h), range(w)):
        xs = np.array(
            [
                [a[_reflect(i + u, h), _reflect(j + v, w)] for v in range(-r, r + 1)]
                for u in range(-r, r + 1)
            ]
        )
        ys = np.array(
            [
                [b[_reflect(i + u, h), _reflect(j + v, w)] for v in range(-r, r + 1)]
                for u in range(-r, r + 1)
            ]
        )
        mx, my = np.sum(w2 * xs), np.sum(w2 * ys)
        vx, vy = np.sum(w2 * (xs - mx) ** 2), np.sum(w2 * (ys - my) ** 2)
        cxy = np.sum(w2 * (xs - mx) * (ys - my))
        vals.append((2 * mx * my + C1) * (2 * cxy + C2) / ((mx**2 + my**2 + C1) * (vx + vy + C2)))
    return float(np.mean(vals))


@pytest.mark.parametrize("shape", [(4, 4), (7, 9)])
def test_ssim_matches_a_pixel_loop_reference(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(5)
    a = rng.random(shape)
    b = np.clip(a + 0.2 * rng.normal(size=shape), 0, 1)
    assert ssim(a, b) == pytest.approx(_ssim_by_loops(a, b), abs=1e-12)


def test_gaussian_filter_matches_scipy() -> None:
    ndimage = pytest.importorskip("scipy.ndimage")
    rng = np.random.default_rng(2)
    for shape in [(3, 5), (30, 41)]:
        a = rng.random(shape)
        want = ndimage.gaussian_filter(a, 1.5, mode="reflect", truncate=3.5)
        np.testing.assert_allclose(gaussian_filter(a), want, atol=1e-12)


def test_ssim_properties() -> None:
    rng = np.random.default_rng(7)
    a = rng.random((24, 32))
    assert ssim(a, a) == pytest.approx(1.0)
    noisy = [ssim(a, np.clip(a + s * rng.normal(size=a.shape), 0, 1)) for s in (0.05, 0.2, 0.5)]
    assert noisy[0] > noisy[1] > noisy[2]
    b = rng.random((24, 32))
    assert ssim(a, b) == pytest.approx(ssim(b, a))
    assert -1.0 <= ssim(a, 1 - a) < 0.0  # anti-correlated structure


def test_different_resolutions_are_compared_at_the_larger() -> None:
    small = np.array([[0.0, 1.0], [0.0, 1.0]])
    big = np.repeat(np.repeat(small, 8, axis=0), 8, axis=1)
    d = difference_map(big, small)
    assert d.shape == (16, 16) and d.dtype == np.float32
    assert attention_cosine(small, big) > 0.95
    assert agreement(small, big).ssim == pytest.approx(ssim(big, small))


def test_difference_and_missed_attention() -> None:
    target = np.array([[0.0, 1.0], [0.0, 1.0]])
    student = np.array([[0.5, 0.25], [0.0, 1.0]])
    np.testing.assert_allclose(difference_map(student, target), [[0.5, -0.75], [0.0, 0.0]])
    assert missed_attention(student, target) == pytest.approx(0.75 / 2.0)
    assert missed_attention(target, target) == 0.0
    assert missed_attention(np.zeros((2, 2)), target) == 1.0
    assert missed_attention(student, np.zeros((2, 2))) == 0.0
    ag = agreement(student, target)
    assert set(ag.to_dict()) == {"cosine", "ssim", "missed"}


def test_pairwise_agreement_keys_match_the_recording_paths() -> None:
    rng = np.random.default_rng(4)
    maps = {"vilam": rng.random((4, 4)), "teacher": rng.random((4, 4)), "vlm": None}
    got = pairwise_agreement(maps)
    assert got["vilam_vs_teacher/ssim"] == pytest.approx(ssim(maps["vilam"], maps["teacher"]))
    assert got["vilam_vs_teacher/cosine"] == pytest.approx(
        attention_cosine(maps["vilam"], maps["teacher"])
    )
    assert got["vilam_vs_vlm/cosine"] is None and got["teacher_vs_vlm/missed"] is None
    assert len(got) == 9
