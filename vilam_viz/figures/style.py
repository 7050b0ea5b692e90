"""Colours and labels shared by the Rerun recordings and the matplotlib figures (no imports of
either library here, so both stages can use it)."""

from __future__ import annotations

import functools
import zlib

import cv2
import numpy as np

from vilam_viz.geometry import Size, resize_map

# Methods of the paper's table plus the human; RGB 0-255.
METHOD_COLORS: dict[str, tuple[int, int, int]] = {
    "human": (240, 240, 240),
    "dwa_lidar": (140, 140, 140),
    "vlm_online": (255, 150, 40),
    "vlm": (255, 150, 40),
    "vanp": (60, 130, 230),
    "teacher": (60, 130, 230),
    "vilam_no_history": (180, 100, 220),
    "vilam": (40, 200, 90),
}
METHOD_LABELS: dict[str, str] = {
    "human": "human (recorded)",
    "dwa_lidar": "DWA (LiDAR)",
    "vlm_online": "VLM online",
    "vlm": "VLM target",
    "vanp": "VANP",
    "teacher": "teacher (VANP)",
    "vilam_no_history": "ViLAM w/o history",
    "vilam": "ViLAM",
    "vilam_people_only": "ViLAM, people-only target",
    "vilam_paper_soc": "ViLAM, paper's soc = max",
}
# A method's row in the closed-loop tables: longer than its figure label, it says what the row is
# here (the online VLM is the ground-truth oracle, the ablations are marked).
TABLE_ROW_LABELS: dict[str, str] = {
    "dwa_lidar": "DWA (LiDAR only)",
    "vlm_online": "VLM online (GT oracle, CoNVOI stand-in)",
    "vanp": "VANP (teacher map)",
    "vilam_no_history": "ViLAM w/o image history",
    "vilam": "ViLAM",
    "vilam_people_only": "ViLAM, people-only target (ablation)",
    "vilam_paper_soc": "ViLAM, paper's soc = max (ablation)",
}
# Attention-map keys and their panel titles.
MAP_LABELS: dict[str, str] = {
    "teacher": "teacher (VANP)",
    "vlm": "VLM target",
    "vilam": "distilled (ViLAM)",
    "vilam_no_history": "distilled w/o history",
    "vilam_people_only": "distilled, people-only target",
}

_PALETTE = [
    (230, 85, 70),
    (70, 190, 200),
    (220, 200, 60),
    (200, 90, 160),
    (120, 170, 60),
    (110, 110, 230),
]


def method_color(name: str) -> tuple[int, int, int]:
    """A method's colour; unknown names (ablation variants) get a stable colour from a palette."""
    base = name.split("/")[-1]
    if base in METHOD_COLORS:
        return METHOD_COLORS[base]
    return _PALETTE[zlib.crc32(base.encode()) % len(_PALETTE)]


def method_label(name: str) -> str:
    """A method's name as figures and tables show it (its key when it has no label)."""
    return METHOD_LABELS.get(name, name)


def map_label(key: str) -> str:
    """A map's name as figures show it (its key when it has no label)."""
    return MAP_LABELS.get(key, key)


_LUT_MAX_PIXELS = 64 * 64


@functools.cache
def jet_lut() -> np.ndarray:
    """(256, 3) uint8 RGB: OpenCV's Jet of every level (the values `applyColorMap` gives)."""
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_JET)
    out = np.ascontiguousarray(lut[:, 0, ::-1])
    out.setflags(write=False)
    return out


def jet_rgba(amap: np.ndarray, *, alpha_max: float = 0.6, gamma: float = 1.0) -> np.ndarray:
    """Jet colours with per-pixel alpha = alpha_max · a^gamma, so cold regions stay see-through.

    (h, w) map in [0, 1] -> (h, w, 4) uint8 RGBA. Rerun's viewer has no Jet colormap, so the
    recordings and the figures both colour maps here (OpenCV's Jet, BGR -> RGB).
    """
    a = np.clip(np.nan_to_num(np.asarray(amap, dtype=np.float32)), 0.0, 1.0)
    if a.ndim != 2:
        raise ValueError(f"attention maps must be 2-D (h, w); got shape {a.shape}")
    u8 = np.round(a * 255).astype(np.uint8)
    if u8.size <= _LUT_MAX_PIXELS:  # a model's map: OpenCV's fixed cost (~0.4 ms) dominates
        rgb = jet_lut()[u8]
    else:
        rgb = cv2.applyColorMap(u8, cv2.COLORMAP_JET)[..., ::-1]
    alpha = np.round(255 * alpha_max * np.power(a, gamma)).astype(np.uint8)
    return np.dstack([rgb, alpha])


def overlay_rgb(image: np.ndarray, amap: np.ndarray, *, alpha_max: float = 0.6) -> np.ndarray:
    """The image with the map (bilinear to image size) alpha-blended on top in Jet colours."""
    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape[:2]
    a = resize_map(amap, Size(width=w, height=h), method="linear")
    rgba = jet_rgba(a, alpha_max=alpha_max).astype(np.float32)
    alpha = rgba[..., 3:] / 255.0
    return np.round(img * (1 - alpha) + rgba[..., :3] * alpha).astype(np.uint8)
