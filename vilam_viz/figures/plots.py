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
from typing import Any

import numpy as np
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon

from vilam_viz.figures.io import save_figure
from vilam_viz.figures.style import jet_lut, map_label, method_color, method_label, overlay_rgb
from vilam_viz.groundtruth import ObstacleGT

__all__ = ["attention_grid", "trajectory_figure", "velocity_figure"]

HUMAN_COLOR = "black"
HUMAN_LW = 2.4
PEOPLE_COLOR = "#d62728"
_OBSTACLE_FACE = {
    "curb": "#ffb000",
    "fence": "#b87333",
    "wall": "#999999",
    "box": "#c8c8c8",
    "pillar": "#7f7f9f",
    "post": "#5f5f5f",
}
_OBSTACLE_OTHER = "#cccccc"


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
    titles: Mapping[str, str] | None = None,
) -> list[Path]:
    """Rows = frames; columns = the image, then each map (teacher, VLM target, distilled, ...)
    overlaid on it in Jet with per-pixel alpha. A missing map (None) leaves its cell blank.

    `titles` names a column instead of its map's label (e.g. the VLM target's source); a colour
    bar beside the grid gives the scale (the colours of `jet_rgba`, opacity growing with the
    value up to `alpha_max`)."""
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
                label = "image" if key == "image" else (titles or {}).get(key, map_label(key))
                ax.set_title(label, fontsize=9)
            if c == 0 and row_titles is not None:
                ax.set_ylabel(row_titles[r], fontsize=8)
    fig.subplots_adjust(wspace=0.03, hspace=0.05)
    if len(cols) > 1:
        scale = ScalarMappable(Normalize(0.0, 1.0), ListedColormap(jet_lut() / 255.0))
        bar = fig.colorbar(scale, ax=axes.ravel().tolist(), fraction=0.025, pad=0.01)
        bar.set_label("attention 0-1", fontsize=8)  # the overlay's opacity grows with it
        bar.ax.tick_params(labelsize=7)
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
    goal_label: str = "goal",
    robot: Sequence[float] | None = None,
    robot_label: str = "robot",
    notes: Sequence[str] = (),
) -> list[Path]:
    """Top-down world view (x right, y up, metres): each method's chosen rollouts (K, 2; NaN
    rows split them), the human's path drawn on top of them, obstacle footprints by kind,
    people's tracks, the goal and (where there is no path) the robot's assumed position.

    Every kind drawn has a legend entry (beside the axes, off the data); `human_label` names the
    reference path (default: the recorded human; e.g. the simulator's expert); `notes` say in
    the figure what the run lacks (e.g. "no human path in this recording")."""
    fig = _figure(6.0, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    handles: list[Any] = []
    handles += _draw_obstacles(ax, obstacles)
    handles += _draw_people(ax, people)
    handles += _draw_rollouts(ax, paths)
    if human is not None and len(human):
        handles += _draw_human_path(ax, human, human_label)
    if robot is not None:
        handles += ax.plot(
            [robot[0]], [robot[1]], "^", color="0.2", ms=9, zorder=2.5, ls="none", label=robot_label
        )
    if goal is not None:
        handles += ax.plot(
            [goal[0]],
            [goal[1]],
            "*",
            color="gold",
            mec="k",
            ms=14,
            zorder=7,
            ls="none",
            label=goal_label,
        )
    _finish_top_down(ax, title, notes, handles)
    return save_figure(fig, out_base, formats)


def _draw_obstacles(ax: Axes, obstacles: Sequence[ObstacleGT]) -> list[Any]:
    """Obstacle footprints filled by kind; one legend patch per kind drawn."""
    kinds = sorted({o.kind for o in obstacles})
    for o in obstacles:
        ax.add_patch(
            Polygon(
                np.asarray(o.polygon),
                closed=True,
                facecolor=_OBSTACLE_FACE.get(o.kind, _OBSTACLE_OTHER),
                edgecolor="0.3",
                lw=0.6,
                alpha=0.8,
                zorder=1,
            )
        )
    return [
        Patch(facecolor=_OBSTACLE_FACE.get(k, _OBSTACLE_OTHER), edgecolor="0.3", alpha=0.8, label=k)
        for k in kinds
    ]


def _draw_people(ax: Axes, people: Mapping[str, np.ndarray] | None) -> list[Any]:
    """People's tracks (dotted), a dot and their id where last seen; one legend entry."""
    tracks = {pid: np.asarray(t) for pid, t in (people or {}).items() if len(t)}
    for pid, t in tracks.items():
        ax.plot(t[:, 0], t[:, 1], ":", color=PEOPLE_COLOR, lw=1.2, zorder=4)
        ax.add_patch(
            Circle((float(t[-1, 0]), float(t[-1, 1])), 0.3, color=PEOPLE_COLOR, alpha=0.6, zorder=4)
        )
        ax.annotate(
            f"person {pid}",
            (float(t[-1, 0]), float(t[-1, 1])),
            xytext=(4, 4),
            textcoords="offset points",
            fontsize=8,
            color=PEOPLE_COLOR,
            zorder=4,
        )
    if not tracks:
        return []
    return [
        Line2D(
            [],
            [],
            ls=":",
            color=PEOPLE_COLOR,
            marker="o",
            ms=6,
            alpha=0.8,
            label="people (tracks; dot: last seen)",
        )
    ]


def _draw_rollouts(ax: Axes, paths: Mapping[str, np.ndarray]) -> list[Any]:
    """Each method's chosen rollouts in its colour, a dot at each one's end; a legend line for
    each method with a finite point."""
    handles: list[Any] = []
    for name, xy in paths.items():
        pts = np.asarray(xy, dtype=np.float64)
        if not len(pts) or not np.isfinite(pts).all(axis=1).any():
            continue
        (line,) = ax.plot(
            pts[:, 0],
            pts[:, 1],
            "-",
            color=_rgb(name),
            lw=1.4,
            alpha=0.9,
            zorder=3,
            label=f"{method_label(name)} (chosen rollouts)",
        )
        ends = _segment_ends(pts)
        ax.plot(ends[:, 0], ends[:, 1], "o", color=_rgb(name), ms=3, zorder=3)
        handles.append(line)
    return handles


def _draw_human_path(ax: Axes, human: np.ndarray, human_label: str | None) -> list[Any]:
    """The human's path on top of the rollouts (white halo), a square where it ends."""
    h = np.asarray(human, dtype=np.float64)
    halo = [patheffects.withStroke(linewidth=HUMAN_LW + 2.5, foreground="white")]
    (line,) = ax.plot(
        h[:, 0],
        h[:, 1],
        "-",
        color=HUMAN_COLOR,
        lw=HUMAN_LW,
        zorder=6,
        path_effects=halo,
        label=human_label or method_label("human"),
    )
    ax.plot(h[-1, 0], h[-1, 1], "s", color=HUMAN_COLOR, ms=5, zorder=6)
    return [line]


def _finish_top_down(ax: Axes, title: str, notes: Sequence[str], handles: list[Any]) -> None:
    """Equal-aspect metric axes, the title, the notes box and the legend beside the axes."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    if notes:
        ax.text(
            0.02,
            0.02,
            "\n".join(notes),
            transform=ax.transAxes,
            fontsize=8,
            ha="left",
            va="bottom",
            zorder=10,
            bbox={"facecolor": "white", "edgecolor": "0.5", "alpha": 0.9},
        )
    if handles:  # beside the axes: the legend never covers the paths
        ax.legend(
            handles=handles,
            fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.02, 1.0),
            borderaxespad=0.0,
            frameon=False,
        )


def _segment_ends(pts: np.ndarray) -> np.ndarray:
    """The last finite point of each NaN-separated segment of `pts` (K, 2)."""
    ok = np.isfinite(pts).all(axis=1)
    nxt = np.append(ok[1:], False)
    return pts[ok & ~nxt]


def velocity_figure(
    times_s: np.ndarray,
    commands: Mapping[str, np.ndarray],
    out_base: Path,
    *,
    human: np.ndarray | None = None,
    title: str = "",
    formats: Sequence[str] = ("png", "pdf"),
    human_label: str | None = None,
) -> list[Path]:
    """v and ω over time: each method's command (K, 2) against the human's (`human_label`
    names it, as in `trajectory_figure`); NaN shows as a gap."""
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
        label = (human_label or method_label(name)) if name == "human" else method_label(name)
        ax_v.plot(t, c[:, 0], label=label, **style)
        ax_w.plot(t, c[:, 1], **style)
    ax_v.set_ylabel("v (m/s)")
    ax_w.set_ylabel("ω (rad/s)")
    ax_w.set_xlabel("time (s)")
    for ax in (ax_v, ax_w):
        ax.grid(True, lw=0.3)
    if series or human is not None:
        ax_v.legend(  # beside the plots, like the trajectories: no line runs under it
            fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            frameon=False,
        )
    if title:
        ax_v.set_title(title, fontsize=10)
    return save_figure(fig, out_base, formats)
