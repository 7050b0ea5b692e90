"""A_vlm, built by one function for training, replay and evaluation: the frontiers' P(f) painted
into their image regions, smoothed, in [0, 1] (absolute: divided by max(1, max A), not min-max)."""

from __future__ import annotations

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.geometry import Size, resize_map
from vilam_viz.vlm.config import FrontierConfig, MapConfig
from vilam_viz.vlm.frontiers import FrontierScores, frontier_masks

_BASES: dict[tuple[object, ...], np.ndarray] = {}


def frontier_basis(
    camera: CameraModel, frontier_cfg: FrontierConfig, map_cfg: MapConfig
) -> np.ndarray:
    """(3, H·W) float32: each frontier's mask, Gaussian-blurred (replicated borders), cached."""
    key = (
        camera.width,
        camera.height,
        camera.K.tobytes(),
        camera.R.tobytes(),
        camera.t.tobytes(),
        frontier_cfg.model_dump_json(),
        map_cfg.sigma_frac,
    )
    basis = _BASES.get(key)
    if basis is None:
        import cv2  # here: a worker builds its model stack without importing OpenCV

        masks = frontier_masks(camera, frontier_cfg).astype(np.float32)  # (3, H, W)
        sigma = map_cfg.sigma_frac * camera.width
        if sigma > 0:
            masks = np.stack(
                [
                    cv2.GaussianBlur(m, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REPLICATE)
                    for m in masks
                ]
            )
        basis = masks.reshape(3, -1)
        if len(_BASES) > 8:
            _BASES.clear()
        _BASES[key] = basis
    return basis


def vlm_map(
    camera: CameraModel,
    scores: FrontierScores,
    frontier_cfg: FrontierConfig,
    map_cfg: MapConfig,
) -> np.ndarray:
    """A_vlm at the camera's resolution: (H, W) float32 in [0, 1], read-only."""
    # Computed as Σ P(f)·blur(mask_f) (the blur is linear, so this equals painting then blurring, to
    # float rounding), with the blurred masks cached per camera: ~1 ms instead of ~70 ms.
    p = np.asarray(scores, dtype=np.float32)  # (3,) left, centre, right
    a = (p @ frontier_basis(camera, frontier_cfg, map_cfg)).reshape(camera.height, camera.width)
    a /= max(1.0, float(a.max(initial=0.0)))
    out = np.clip(a, 0.0, 1.0, out=a)
    out.setflags(write=False)
    return out


def resample_map(a: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resample a map to the model's resolution `size` = (h, w) by area averaging (float32)."""
    h, w = size
    if a.shape == (h, w):
        return np.asarray(a, dtype=np.float32)
    out = resize_map(a, Size(width=w, height=h))  # area averaging when shrinking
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
