"""Figures: valid PNG and PDF files written atomically, with what was asked drawn in them."""

from __future__ import annotations

import html
import re
import warnings
from pathlib import Path

import cv2
import matplotlib
import numpy as np
import pytest

from vilam_viz.figures.plots import attention_grid, trajectory_figure, velocity_figure
from vilam_viz.figures.style import jet_rgba, method_color, overlay_rgb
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


def _svg_text(path: Path) -> str:
    """The text an SVG figure draws (written with svg.fonttype none, so text stays text)."""
    return html.unescape(path.read_text(encoding="utf-8"))


def _near(img_bgr: np.ndarray, rgb: tuple[int, int, int], tol: int = 12) -> np.ndarray:
    diff = np.abs(img_bgr[..., ::-1].astype(int) - np.asarray(rgb)).max(axis=-1)
    return diff <= tol


def test_human_is_drawn_on_top_of_the_rollouts(tmp_path: Path) -> None:
    """The rollouts start where the human is; the human's line must stay visible over them."""
    t = np.linspace(0, 8, 81)
    human = np.stack([t, 0.3 * np.sin(t)], axis=1)
    green = method_color("vilam")

    def render(offset: float, name: str) -> np.ndarray:
        (png,) = trajectory_figure(
            {"vilam": human + np.array([0.0, offset])},
            tmp_path / name,
            human=human,
            formats=["png"],
        )
        img = cv2.imread(str(png))
        assert img is not None
        return img

    under = render(0.0, "same")  # the rollout lies exactly under the human's path
    beside = render(1.0, "beside")  # control: the same rollout 1 m away
    black = _near(under, (0, 0, 0), 40)
    assert black.sum() > 1500  # the human's thick line (and little else is black)
    # only the legend's swatch is left of the green rollout under the human's line
    assert _near(under, green, 30).sum() < 0.2 * _near(beside, green, 30).sum()


def test_trajectory_legend_names_every_kind_and_what_is_missing(tmp_path: Path) -> None:
    t = np.linspace(0, 6, 61)
    human = np.stack([t, np.zeros_like(t)], axis=1)
    obstacles = [
        ObstacleGT(1, "curb", [(2, -1), (6, -1), (6, -0.8), (2, -0.8)], 0.1),
        ObstacleGT(2, "fence", [(2, 1), (6, 1), (6, 1.1), (2, 1.1)], 1.0),
        ObstacleGT(3, "box", [(7, 0.5), (7.5, 0.5), (7.5, 1), (7, 1)], 0.5),
    ]
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        _, svg = trajectory_figure(
            {"dwa_lidar": human + 0.2},
            tmp_path / "traj",
            human=human,
            human_label="expert's path (the simulator's driver)",
            obstacles=obstacles,
            people={"7": human[::10] + np.array([0.0, 2.0])},
            goal=(6, 0),
            notes=["no LiDAR in this recording"],
            formats=["png", "svg"],
        )
    text = _svg_text(svg)
    for want in (
        "expert's path (the simulator's driver)",
        "curb",
        "fence",
        "box",
        "people (tracks; dot: last seen)",
        "person 7",
        "DWA (LiDAR) (chosen rollouts)",
        "goal",
        "no LiDAR in this recording",
    ):
        assert want in text, want
    assert "human (recorded)" not in text
    assert re.search(r"font-size:\s*8px[^>]*>person 7", svg.read_text()), "person label 8 pt"


def test_an_empty_trajectory_figure_says_so_without_warnings(tmp_path: Path) -> None:
    with warnings.catch_warnings(), matplotlib.rc_context({"svg.fonttype": "none"}):
        warnings.simplefilter("error")  # matplotlib's "No artists with labels found" is gone
        (svg,) = trajectory_figure(
            {}, tmp_path / "empty", notes=["no human path in this recording"], formats=["svg"]
        )
        velocity_figure(np.zeros(0), {}, tmp_path / "vw", formats=["svg"])
    assert "no human path in this recording" in _svg_text(svg)


def test_attention_grid_has_a_colour_scale_and_names_the_vlm_source(tmp_path: Path) -> None:
    images = [np.full((96, 128, 3), 128, np.uint8)]
    zero = np.zeros((4, 4), np.float32)  # no overlay colour: saturated colours are the bar's
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        png, svg = attention_grid(
            images,
            {"teacher": [zero], "vlm": [zero]},
            tmp_path / "grid",
            titles={"vlm": "VLM target\noracle-scene-v1 (oracle)"},
            formats=["png", "svg"],
        )
    text = _svg_text(svg)
    assert "oracle-scene-v1 (oracle)" in text and "attention 0-1" in text
    img = cv2.imread(str(png))
    assert img is not None
    lut = jet_rgba(np.linspace(0, 1, 256)[None, :])[0, :, :3]
    lo, hi = _near(img, tuple(lut[5]), 20), _near(img, tuple(lut[250]), 20)
    assert lo.sum() > 20 and hi.sum() > 20  # the bar's two ends
    assert np.nonzero(hi)[0].mean() < np.nonzero(lo)[0].mean()  # 1 at the top, 0 below
    (bare,) = attention_grid(images, {}, tmp_path / "bare", formats=["png"])  # no maps, no bar
    plain = cv2.imread(str(bare))
    assert plain is not None and not _near(plain, tuple(lut[250]), 20).any()
