"""Camera images -> network input: resize to the model's H×W and scale to [0, 1]."""

# VANP's parser centre-crops to 4:3 and resizes to 320×240 before its dataloader resizes to 98×126;
# here the whole frame is resized directly (identical for 4:3 cameras such as the RealSense at
# 640×480), so map pixels line up with the full camera image.

from __future__ import annotations

import numpy as np
import torch

from vilam_viz.errors import ModelError


def resize_rgb(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """RGB uint8 (H0, W0, 3) -> uint8 (H, W, 3); area averaging when shrinking (antialiased)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ModelError(f"expected an RGB image H×W×3, got shape {rgb.shape}")
    h, w = size
    if rgb.shape[:2] == (h, w):
        return np.ascontiguousarray(rgb, dtype=np.uint8)
    import cv2  # here: a worker builds its model stack without importing OpenCV

    shrink = rgb.shape[0] >= h and rgb.shape[1] >= w
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    return cv2.resize(np.ascontiguousarray(rgb, dtype=np.uint8), (w, h), interpolation=interp)


def to_input(rgb: np.ndarray | torch.Tensor) -> torch.Tensor:
    """uint8 (H, W, 3) or (N, H, W, 3) -> float32 (N, 3, H, W) in [0, 1].

    numpy images are converted in numpy (one division, the same IEEE float32 quotients as
    torch's): torch's two small parallel ops cost 5.6 ms wall / 7.2 ms CPU a frame against
    1.5 / 2.5 right after OpenCV's threads on the loaded 2-core machine (resize included,
    640×480 -> 98×126, 2026-12-24). Either way the result is a permuted view of (N, H, W, 3)
    data, i.e. channels-last strides: the convolutions pick their kernels by the input's
    layout, so an NCHW-contiguous input would round differently (and ran max-pooling 6× slower)."""
    if isinstance(rgb, np.ndarray) and rgb.dtype == np.uint8 and rgb.ndim in (3, 4):
        a = rgb[None] if rgb.ndim == 3 else rgb
        if a.shape[-1] != 3:
            raise ModelError(f"expected RGB images (N,)H×W×3, got shape {tuple(rgb.shape)}")
        out = np.empty(a.shape, np.float32)
        np.divide(a, np.float32(255.0), out=out, dtype=np.float32)
        return torch.from_numpy(out).permute(0, 3, 1, 2)
    t = torch.as_tensor(rgb)
    if t.ndim == 3:
        t = t[None]
    if t.ndim != 4 or t.shape[-1] != 3:
        raise ModelError(f"expected RGB images (N,)H×W×3, got shape {tuple(t.shape)}")
    return t.permute(0, 3, 1, 2).float().div_(255.0)


def prepare(rgb: np.ndarray, size: tuple[int, int]) -> torch.Tensor:
    """One camera image -> (1, 3, H, W) network input in [0, 1]."""
    return to_input(resize_rgb(rgb, size))
