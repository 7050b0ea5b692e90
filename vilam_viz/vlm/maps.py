"""A_vlm: frontier scores P(f) painted into their image regions, smoothed, kept in [0, 1].

Normalisation keeps absolute meaning: regions are disjoint and each P(f) is in [0, 1], and a
Gaussian blur with replicated borders never leaves the range of its input, so the map is divided
by max(1, max A) (a no-op unless rounding overshoots) rather than min-max scaled. A scene
with every P(f) = 0.1 stays a faint map, not a saturated one, and an all-zero map stays zero.
"""

from __future__ import annotations

import cv2
import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.vlm.config import FrontierConfig, MapConfig
from vilam_viz.vlm.frontiers import FrontierScores, frontier_masks


def paint_scores(masks: np.ndarray, scores: FrontierScores) -> np.ndarray:
    """(H, W) float32 with each frontier's pixels set to its P(f), zero elsewhere."""
    p = np.asarray(scores, dtype=np.float32)  # (3,) left, centre, right
    return np.tensordot(p, masks.astype(np.float32), axes=1)  # (H, W)


def smooth_and_normalise(painted: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian-smooth a painted map (replicated borders) and scale it by 1 / max(1, max)."""
    a: np.ndarray = np.asarray(painted, dtype=np.float32)
    if sigma_px > 0:
        a = cv2.GaussianBlur(a, (0, 0), sigmaX=sigma_px, borderType=cv2.BORDER_REPLICATE)
    a = a / max(1.0, float(a.max(initial=0.0)))
    return np.clip(a, 0.0, 1.0).astype(np.float32, copy=False)


def vlm_map(
    camera: CameraModel,
    scores: FrontierScores,
    frontier_cfg: FrontierConfig,
    map_cfg: MapConfig,
) -> np.ndarray:
    """A_vlm at the camera's image resolution: (H, W) float32 in [0, 1], for display."""
    painted = paint_scores(frontier_masks(camera, frontier_cfg), scores)
    return smooth_and_normalise(painted, map_cfg.sigma_frac * camera.width)


def resample_map(a: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resample a map to the model's resolution `size` = (h, w) by area averaging (float32)."""
    h, w = size
    if a.shape == (h, w):
        return np.asarray(a, dtype=np.float32)
    interp = cv2.INTER_AREA if h <= a.shape[0] and w <= a.shape[1] else cv2.INTER_LINEAR
    out = cv2.resize(np.asarray(a, dtype=np.float32), (w, h), interpolation=interp)
    return np.clip(out, 0.0, 1.0).astype(np.float32, copy=False)


def vlm_map_at(
    camera: CameraModel,
    scores: FrontierScores,
    frontier_cfg: FrontierConfig,
    map_cfg: MapConfig,
    size: tuple[int, int],
) -> np.ndarray:
    """A_vlm resampled to the model's map resolution `size` = (h, w), for the distillation loss."""
    return resample_map(vlm_map(camera, scores, frontier_cfg, map_cfg), size)
