"""Matplotlib figures from plain arrays: the attention comparison grid, top-down trajectories
against the human, v/ω over time."""

# Matplotlib figures from plain arrays: the attention comparison grid (as in the paper's attention
# figure), top-down trajectories of each method against the human, v/ω over time.
#
# Uses `matplotlib.figure.Figure` with the Agg canvas directly (no pyplot, no global backend
# switch), so it runs headless and does not disturb an interactive session.

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from vilam_viz.figures.io import save_figure
from vilam_viz.figures.style import map_label, method_color, method_label, overlay_rgb
from vilam_viz.groundtruth import ObstacleGT

__all__ = ["attention_grid", "trajectory_figure", "velocity_figure"]

HUMAN_COLOR = "black"
_OBSTACLE_FACE = {"curb": "#ffb000", "fence": "#b87333", "wall": "#999999"}


def _rgb(name: str) -> tuple[float, float, float]:
    if name == "human":
        return (0.0, 0.0, 0.0)
    r, g, b = method_color(name)
    return (r / 255, g / 255, b / 255)


def _figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def attention_grid(
    images: Sequence[np.ndarray],
    maps: Mapping[str, Sequence[np.ndarray | None]],
    out_base: Path,
    *,
    row_titles: Sequence[str] | None = None,
    alpha_max: float = 0.6,
    formats: Sequence[str] = ("png", "pdf"),
) -> list[Path]:
    """Rows = frames; columns = the image, then each map (teacher, VLM target, distilled, ...)
    overlaid on it in Jet with per-pixel alpha. A missing map (None) leaves its cell blank."""
    n = len(images)
    if n == 0:
        raise ValueError("attention_grid needs at least one frame")
    for key, seq in maps.items():
        if len(seq) != n:
            raise ValueError(f"map {key!r} has {len(seq)} entries for {n} images")
    cols = ["image", *maps]
    h, w = np.asarray(images[0]).shape[:2]
    cell = 2.6
    fig = _figure(cell * len(cols), cell * n * h / w + 0.4)
    axes = fig.subplots(n, len(cols), squeeze=False)
    for r in range(n):
        for c, key in enumerate(cols):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            if key == "image":
                ax.imshow(images[r])
            else:
                amap = maps[key][r]
                if amap is None:
                    ax.set_facecolor("0.9")
                    ax.text(0.5, 0.5, "n/a", ha="center", va="center", transform=ax.transAxes)
                else:
                    ax.imshow(overlay_rgb(images[r], amap, alpha_max=alpha_max))
            if r == 0:
                ax.set_title("image" if key == "image" else map_label(key), fontsize=9)
            if c == 0 and row_titles is not None:
                ax.set_ylabel(row_titles[r], fontsize=8)
    fig.subplots_adjust(wspace=0.03, hspace=0.05)
    return save_figure(fig, out_base, formats)


def trajectory_figure(
    paths: Mapping[str, np.ndarray],
    out_base: Path,
    *,
    human: np.ndarray | None = None,
    obstacles: Sequence[ObstacleGT] = (),
    people: Mapping[str, np.ndarray] | None = None,
    goal: Sequence[float] | None = None,
    title: str = "",
    formats: Sequence[str] = ("png", "pdf"),
    human_label: str | None = None,
) -> list[Path]:
    """Top-down world view (x right, y up, metres): each method's driven path (K, 2), the
    human's path, obstacle footprints by kind, people's tracks and the goal. `human_label`
    names the reference path (default: the recorded human; e.g. the simulator's expert)."""
    fig = _figure(6.0, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    for o in obstacles:
        ax.add_patch(
            Polygon(
                np.asarray(o.polygon),
                closed=True,
                facecolor=_OBSTACLE_FACE.get(o.kind, "#cccccc"),
                edgecolor="0.3",
                lw=0.6,
                alpha=0.8,
                label=None,
            )
        )
    for pid, track in (people or {}).items():
        t = np.asarray(track)
        ax.plot(t[:, 0], t[:, 1], ":", color="#d62728", lw=1.0)
        ax.add_patch(Circle((float(t[-1, 0]), float(t[-1, 1])), 0.3, color="#d62728", alpha=0.6))
        ax.annotate(str(pid), (float(t[-1, 0]), float(t[-1, 1])), fontsize=6)
    if human is not None and len(human):
        h = np.asarray(human)
        ax.plot(
            h[:, 0],
            h[:, 1],
            "--",
            color=HUMAN_COLOR,
            lw=2.0,
            label=human_label or method_label("human"),
        )
    for name, xy in paths.items():
        p = np.asarray(xy)
        if len(p):
            ax.plot(p[:, 0], p[:, 1], "-", color=_rgb(name), lw=1.6, label=method_label(name))
            ax.plot(p[-1, 0], p[-1, 1], "o", color=_rgb(name), ms=3)
    if goal is not None:
        ax.plot([goal[0]], [goal[1]], "*", color="gold", mec="k", ms=14, label="goal")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="best")
    return save_figure(fig, out_base, formats)


def velocity_figure(
    times_s: np.ndarray,
    commands: Mapping[str, np.ndarray],
    out_base: Path,
    *,
    human: np.ndarray | None = None,
    title: str = "",
    formats: Sequence[str] = ("png", "pdf"),
) -> list[Path]:
    """v and ω over time: each method's command (K, 2) against the human's; NaN shows as a gap."""
    t = np.asarray(times_s, dtype=np.float64)
    fig = _figure(7.0, 4.2)
    ax_v, ax_w = fig.subplots(2, 1, sharex=True)
    series = dict(commands)
    for name, cmd in [*series.items(), *([("human", human)] if human is not None else [])]:
        c = np.asarray(cmd, dtype=np.float64)
        if c.shape != (len(t), 2):
            raise ValueError(f"{name}: commands must be ({len(t)}, 2); got {c.shape}")
        style = {
            "color": _rgb(name),
            "lw": 2.0 if name == "human" else 1.2,
            "ls": "--" if name == "human" else "-",
        }
        ax_v.plot(t, c[:, 0], label=method_label(name), **style)
        ax_w.plot(t, c[:, 1], **style)
    ax_v.set_ylabel("v (m/s)")
    ax_w.set_ylabel("ω (rad/s)")
    ax_w.set_xlabel("time (s)")
    for ax in (ax_v, ax_w):
        ax.grid(True, lw=0.3)
    ax_v.legend(fontsize=7, ncol=3, loc="best")
    if title:
        ax_v.set_title(title, fontsize=10)
    return save_figure(fig, out_base, formats)
