"""Figures: valid PNG and PDF files written atomically, with what was asked drawn in them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from vilam_viz.figures.plots import attention_grid, trajectory_figure, velocity_figure
from vilam_viz.figures.style import jet_rgba, overlay_rgb
from vilam_viz.groundtruth import ObstacleGT


def check_files(paths: list[Path]) -> np.ndarray:
    png, pdf = paths
    assert png.suffix == ".png" and pdf.suffix == ".pdf"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = pdf.read_bytes()
    assert data[:5] == b"%PDF-" and b"%%EOF" in data[-32:]
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
    assert not [p for p in png.parent.iterdir() if p.name.endswith(".tmp")]
    return img


def test_attention_grid(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    images = [np.full((96, 128, 3), 120, np.uint8) for _ in range(2)]
    hot = np.zeros((4, 4), np.float32)
    hot[:, 2:] = 1.0
    maps = {
        "teacher": [hot, rng.random((4, 4))],
        "vlm": [rng.random((96, 128)), None],
        "vilam": [hot, hot],
    }
    img = check_files(
        attention_grid(images, maps, tmp_path / "attention", row_titles=["frame 120", "frame 240"])
    )
    assert img.shape[1] > img.shape[0]  # four columns, two rows
    with pytest.raises(ValueError, match="entries"):
        attention_grid(images, {"teacher": [hot]}, tmp_path / "bad")


def test_overlay_blends_hot_regions_only() -> None:
    image = np.full((8, 8, 3), 100, np.uint8)
    amap = np.zeros((8, 8), np.float32)
    amap[:, 4:] = 1.0
    out = overlay_rgb(image, amap, alpha_max=0.6)
    assert (out[:, :2] == 100).all()  # cold: untouched
    red = jet_rgba(np.ones((1, 1)))[0, 0, :3].astype(float)
    np.testing.assert_allclose(out[0, 7], np.round(100 * 0.4 + red * 153 / 255 * 1.0), atol=1)


def test_trajectory_and_velocity_figures(tmp_path: Path) -> None:
    t = np.linspace(0, 10, 101)
    human = np.stack([t, 0.2 * np.sin(t)], axis=1)
    paths = {"dwa_lidar": np.stack([t, 0.5 * np.sin(t)], axis=1), "vilam": human + 0.05}
    obstacles = [ObstacleGT(1, "curb", [(2, -1), (6, -1), (6, -0.8), (2, -0.8)], 0.1)]
    check_files(
        trajectory_figure(
            paths,
            tmp_path / "traj",
            human=human,
            obstacles=obstacles,
            people={"1": human[::10] + np.array([0.0, 1.0])},
            goal=(10, 0),
            title="scenario 2 (synthetic)",
        )
    )
    cmds = {"vilam": np.stack([np.full_like(t, 0.5), np.sin(t)], axis=1)}
    cmds["vilam"][40:45] = np.nan
    check_files(
        velocity_figure(
            t, cmds, tmp_path / "vw", human=np.stack([np.full_like(t, 0.6), np.cos(t)], axis=1)
        )
    )
    with pytest.raises(ValueError, match="commands must be"):
        velocity_figure(t, {"x": np.zeros((3, 2))}, tmp_path / "bad")


def test_pdf_is_deterministic(tmp_path: Path) -> None:
    t = np.linspace(0, 1, 5)
    a = velocity_figure(t, {"vilam": np.zeros((5, 2))}, tmp_path / "a")
    b = velocity_figure(t, {"vilam": np.zeros((5, 2))}, tmp_path / "b")
    assert a[1].read_bytes() == b[1].read_bytes()
