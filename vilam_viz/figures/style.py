"""Colours and labels shared by the Rerun recordings and the matplotlib figures (no imports of
either library here, so both stages can use it)."""

from __future__ import annotations

import zlib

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
}
# Attention-map keys and their panel titles.
MAP_LABELS: dict[str, str] = {
    "teacher": "teacher (VANP)",
    "vlm": "VLM target",
    "vilam": "distilled (ViLAM)",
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
    return METHOD_LABELS.get(name, name)


def map_label(key: str) -> str:
    return MAP_LABELS.get(key, key)
