"""A_vlm: P(f) painted into the frontier regions, smoothed, absolute values kept."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.vlm.config import FrontierConfig, MapConfig
from vilam_viz.vlm.frontiers import FrontierScores, frontier_masks
from vilam_viz.vlm.maps import resample_map, vlm_map, vlm_map_at

CAM = CameraModel.from_config(CameraConfig())
FR = FrontierConfig()


def _interior(mask: np.ndarray, dist_px: float) -> np.ndarray:
    """Pixels of `mask` farther than `dist_px` from its boundary (image borders don't count)."""
    padded = cv2.copyMakeBorder(mask.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_REPLICATE)
    d = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1]
    return d > dist_px


@pytest.mark.parametrize("scores", [(0.2, 0.9, 0.5), (1.0, 0.0, 0.35), (0.05, 0.05, 0.05)])
def test_map_equals_p_inside_each_region(scores: tuple[float, float, float]) -> None:
    cfg = MapConfig(sigma_frac=0.02)
    a = vlm_map(CAM, FrontierScores(*scores), FR, cfg)
    assert a.shape == (480, 640) and a.dtype == np.float32
    assert a.min() >= 0.0 and a.max() <= 1.0
    sigma = cfg.sigma_frac * CAM.width
    masks = frontier_masks(CAM, FR)
    for i, p in enumerate(scores):
        inner = _interior(masks[i], 4 * sigma)
        assert inner.sum() > 200
        np.testing.assert_allclose(a[inner], p, atol=2e-3)
    outside = _interior(~masks.any(axis=0), 4 * sigma)
    np.testing.assert_allclose(a[outside], 0.0, atol=2e-3)


def test_no_smoothing_paints_exact_values() -> None:
    a = vlm_map(CAM, FrontierScores(0.3, 0.6, 0.9), FR, MapConfig(sigma_frac=0.0))
    masks = frontier_masks(CAM, FR)
    for i, p in enumerate((0.3, 0.6, 0.9)):
        assert np.all(a[masks[i]] == np.float32(p))
    assert np.all(a[~masks.any(axis=0)] == 0.0)


def test_absolute_meaning_is_kept_not_min_max_scaled() -> None:
    zero = vlm_map(CAM, FrontierScores(0.0, 0.0, 0.0), FR, MapConfig())
    assert not zero.any()  # nothing crowded: an all-zero map, not NaN
    faint = vlm_map(CAM, FrontierScores(0.1, 0.1, 0.1), FR, MapConfig())
    assert 0.099 < faint.max() <= 0.1 + 1e-6  # equal low scores stay low


def test_resampled_to_model_resolution() -> None:
    a = vlm_map(CAM, FrontierScores(0.2, 0.9, 0.5), FR, MapConfig())
    small = resample_map(a, (98, 126))
    assert small.shape == (98, 126) and small.dtype == np.float32
    assert small.min() >= 0.0 and small.max() <= 1.0
    # area averaging keeps the mean (up to edge effects of the integer scale)
    assert small.mean() == pytest.approx(a.mean(), rel=0.02)
    same = vlm_map_at(CAM, FrontierScores(0.2, 0.9, 0.5), FR, MapConfig(), (98, 126))
    np.testing.assert_array_equal(same, small)
    tiny = resample_map(a, (4, 4))
    assert tiny.shape == (4, 4) and tiny[:1].max() < 1e-6  # top row: sky, nothing painted
