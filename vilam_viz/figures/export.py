"""Figures and tables from a finished (or interrupted) run directory, without running models: the
attention grid, top-down trajectories, v/ω over time, the metrics table (.md/.csv/.tex)."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from vilam_viz.config import StrictModel
from vilam_viz.core.config import TEACHER_MAP, VLM_MAP
from vilam_viz.errors import ReplayError
from vilam_viz.groundtruth import ObstacleGT
from vilam_viz.replay.describe import (
    human_command_label,
    human_kind,
    human_path_label,
    read_run_config,
    vlm_target_source,
)
from vilam_viz.replay.results import keyframe_indices, read_frames, read_keyframe
from vilam_viz.rundirs import FIGURES_DIR, METRICS_NAME, WORLD_NAME

__all__ = [
    "ExportResult",
    "FigureConfig",
    "export_run",
    "load_metrics",
    "metrics_rows",
    "pick_frames",
]

log = logging.getLogger(__name__)

TABLE_COLUMNS = (
    # key, label, higher is better, format
    ("dv", "abs Δv (m/s) ↓", False, "{:.3f}"),
    ("dw", "abs Δω (rad/s) ↓", False, "{:.3f}"),
    ("frechet", "Fréchet (m) ↓", False, "{:.3f}"),
    ("frechet_median", "Fréchet median (m) ↓", False, "{:.3f}"),
    ("admissible", "admissible (%) ↑", True, "{:.0f}"),
)


class FigureConfig(StrictModel):
    """Options of `vilam-viz export` (--config / --set)."""

    formats: list[Literal["png", "pdf", "svg"]] = Field(
        default_factory=lambda: list[Literal["png", "pdf", "svg"]](["png", "pdf"]),
        description="figure file formats",
    )
    grid_frames: int = Field(
        4,
        ge=1,
        description="frames in the attention grid without --frames: up to half where the student "
        "missed most of the VLM target (bookmarks), the rest spread over the run",
    )
    rollout_every_s: float = Field(
        1.0, gt=0, description="trajectories: draw each method's chosen rollout once per period, s"
    )
    obstacle_margin_m: float = Field(
        4.0, ge=0, description="trajectories: draw obstacles within this of the paths, m"
    )


@dataclass
class ExportResult:
    paths: list[Path] = field(default_factory=list)
    frames: list[int] = field(default_factory=list)  # the frames in the attention grid
    notes: list[str] = field(default_factory=list)


def load_metrics(run_dir: Path) -> dict[str, Any]:
    """A run's metrics.json (ReplayError naming the file when missing or unreadable)."""
    path = Path(run_dir) / METRICS_NAME
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ReplayError(f"{path}: not a replay run directory (no {METRICS_NAME})") from err
    except (OSError, ValueError) as err:
        raise ReplayError(f"{path}: unreadable metrics ({err})") from err
    if not isinstance(data, dict) or "summary" not in data:
        raise ReplayError(f"{path}: not a vilam-viz replay metrics file")
    return data


def _mean(summary: dict[str, Any], key: str, stat: str = "mean") -> float | None:
    s = summary.get(key)
    return None if s is None else s.get(stat)


def metrics_rows(metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per method: mean |Δv|, |Δω|, Fréchet (mean and median), admissible share (%)."""
    s = metrics["summary"]
    rows = []
    # without a LiDAR the collision check is off: an 'admissible' share would read as a result
    no_lidar = any(
        x.get("role") == "scan" and x.get("status") == "absent" for x in metrics.get("inputs", [])
    )
    for m in metrics.get("methods", []):
        adm = None if no_lidar else _mean(s, f"{m}/admissible")
        rows.append(
            {
                "method": m,
                "dv": _mean(s, f"{m}/dv"),
                "dw": _mean(s, f"{m}/dw"),
                "frechet": _mean(s, f"{m}/frechet"),
                "frechet_median": _mean(s, f"{m}/frechet", "median"),
                "admissible": None if adm is None else 100.0 * adm,
            }
        )
    return rows


def pick_frames(
    requested: Sequence[int] | None, keyframes: Sequence[int], n_default: int = 4
) -> tuple[list[int], list[str]]:
    """Keyframes for the attention grid: the nearest stored one to each requested frame (said
    so when it differs), or the ones nearest `n_default` frames evenly spaced over the run (by
    frame number: the bookmarked frames are keyframes too, and cluster)."""
    if not keyframes:
        return [], ["no keyframes stored in this run; attention grid skipped"]
    keys = np.asarray(sorted(keyframes))
    notes: list[str] = []
    if not requested:
        spots = np.linspace(keys[0], keys[-1], min(n_default, len(keys)))
        idx = np.unique([int(np.argmin(np.abs(keys - f))) for f in spots])
        return [int(keys[int(i)]) for i in idx], notes
    out = []
    for f in requested:
        k = int(keys[int(np.argmin(np.abs(keys - f)))])
        if k != f:
            notes.append(f"frame {f}: no keyframe stored; using the nearest, frame {k}")
        if k not in out:
            out.append(k)
    return out, notes


def _world(run_dir: Path) -> dict[str, Any]:
    path = run_dir / WORLD_NAME
    if not path.exists():
        return {}
    try:
        data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        log.warning("%s: unreadable; trajectories drawn without obstacles", path)
        return {}
    return data


def export_run(
    run_dir: Path,
    frames: Sequence[int] | None = None,
    *,
    out_dir: Path | None = None,
    cfg: FigureConfig | None = None,
) -> ExportResult:
    """Write `figures/` in `run_dir` (or `out_dir`): attention_grid, trajectories, velocities
    (PNG + PDF) and metrics_table (.md, .csv, .tex)."""
    cfg = cfg or FigureConfig()
    run_dir = Path(run_dir)
    metrics = load_metrics(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / FIGURES_DIR
    res = ExportResult()
    run_cfg = read_run_config(run_dir)
    try:
        lines = read_frames(run_dir)
    except FileNotFoundError:
        lines = []
        res.notes.append("no frames.jsonl: trajectory and velocity figures skipped")
    _export_attention_grid(run_dir, frames, lines, metrics, run_cfg, cfg, out, res)
    if lines:
        _export_trajectories(run_dir, lines, metrics, cfg, out, res)
        _export_velocities(run_dir, lines, metrics, cfg, out, res)
    _export_tables(run_dir, metrics, out, res)
    return res


def _default_grid_frames(
    stored: list[int], metrics: dict[str, Any], cfg: FigureConfig
) -> list[int]:
    """The attention grid's frames without --frames: up to half where the VLM target saw most
    that the student missed (bookmarks), the rest spread over the run, all kept apart."""
    missed = sorted(
        (b for b in metrics.get("bookmarks", []) if b.get("kind") == "student_missed_target"),
        key=lambda b: -(b.get("value") or 0.0),
    )
    want: list[int] = []
    # frames apart in the grid (the bookmarked frames are keyframes too, so not a count)
    spread = max(1, (stored[-1] - stored[0]) // (2 * cfg.grid_frames))
    for k in pick_frames([int(b["frame"]) for b in missed], stored)[0]:
        if len(want) < cfg.grid_frames // 2 and all(abs(k - w) >= spread for w in want):
            want.append(k)
    for k in pick_frames(None, stored, cfg.grid_frames + len(want))[0]:
        if len(want) < cfg.grid_frames and all(abs(k - w) >= spread for w in want):
            want.append(k)
    return sorted(want)


def _export_attention_grid(
    run_dir: Path,
    frames: Sequence[int] | None,
    lines: list[dict[str, Any]],
    metrics: dict[str, Any],
    run_cfg: dict[str, Any],
    cfg: FigureConfig,
    out: Path,
    res: ExportResult,
) -> None:
    """The attention grid of the picked keyframes (teacher, VLM target, then the students,
    ViLAM first), one row per frame; its frames and notes go into `res`."""
    from vilam_viz.figures.plots import attention_grid

    stored = keyframe_indices(run_dir)
    if not frames and stored:
        frames = _default_grid_frames(stored, metrics, cfg)
    picked, notes = pick_frames(frames, stored, cfg.grid_frames)
    res.notes += notes
    if not picked:
        return
    times_of = {ln["frame"]: ln["time_s"] for ln in lines}
    images, rows, titles = [], [], []
    for f in picked:
        img, maps, stale = read_keyframe(run_dir, f)
        images.append(img)
        rows.append(maps)
        t = times_of.get(f)
        when = f"t = {t:.1f} s" if t is not None else ""
        titles.append(f"frame {f} · {when}" + (" (VLM stale)" if stale else ""))
    students = {k for m in rows for k in m} - {TEACHER_MAP, VLM_MAP}
    keys = [TEACHER_MAP, VLM_MAP, *sorted(students, key=lambda k: (k != "vilam", k))]
    keys = [k for k in keys if any(k in m for m in rows)]
    grid = {k: [m.get(k) for m in rows] for k in keys}
    source = vlm_target_source(metrics, run_cfg)
    res.paths += attention_grid(
        images,
        grid,
        out / "attention_grid",
        row_titles=titles,
        formats=cfg.formats,
        titles={VLM_MAP: f"VLM target\n{source}"} if source else None,
    )
    res.frames = picked


def _whose(kind: str) -> str:
    """The human's role in a figure title ("the expert's", "the teleoperator's", ...)."""
    return {"expert": "the expert's", "teleoperator": "the teleoperator's"}.get(
        kind if kind != "derived" else "teleoperator", "the human's"
    )


def _rollout_paths(
    lines: list[dict[str, Any]], methods: list[str], rollout_every_s: float
) -> dict[str, np.ndarray]:
    """Each method's chosen rollouts, one per `rollout_every_s`, as one NaN-separated polyline."""
    paths: dict[str, np.ndarray] = {}
    every = max(1, round(rollout_every_s / max(_period(lines), 1e-6)))
    for m in methods:
        segs = []
        for ln in lines[::every]:
            mm = (ln.get("methods") or {}).get(m)
            if mm and mm.get("rollout"):
                segs.append(np.asarray(mm["rollout"], dtype=np.float64))
                segs.append(np.full((1, 2), np.nan))
        if segs:
            paths[m] = np.concatenate(segs)
    return paths


def _obstacles_near(
    world: dict[str, Any], drawn: list[np.ndarray], margin_m: float
) -> list[ObstacleGT]:
    """world.json's obstacles, only those within `margin_m` of what was driven when anything
    was (scenery far away shrinks the plot)."""
    obstacles = [
        ObstacleGT(o["id"], o["kind"], [tuple(p) for p in o["polygon"]], 0.0)
        for o in world.get("obstacles", [])
    ]
    if not drawn:
        return obstacles
    pts = np.concatenate(drawn)
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    return [
        o
        for o in obstacles
        if np.any(np.all((np.asarray(o.polygon) >= lo) & (np.asarray(o.polygon) <= hi), axis=1))
    ]


def _export_trajectories(
    run_dir: Path,
    lines: list[dict[str, Any]],
    metrics: dict[str, Any],
    cfg: FigureConfig,
    out: Path,
    res: ExportResult,
) -> None:
    """The top-down figure: each method's chosen rollouts vs the human's path, with the
    obstacles near them, the people, the goal and what the figure lacks."""
    from vilam_viz.figures.plots import trajectory_figure

    kind = human_kind(metrics)
    name = metrics.get("name", run_dir.name)
    world = _world(run_dir)
    human = np.array([ln["pose"][:2] for ln in lines if ln.get("pose")], dtype=np.float64)
    paths = _rollout_paths(lines, list(metrics.get("methods", [])), cfg.rollout_every_s)
    drawn = [p for p in [human, *paths.values()] if len(p)]
    obstacles = _obstacles_near(world, drawn, cfg.obstacle_margin_m)
    people: dict[str, list[tuple[float, float]]] = {}
    for ln in lines:
        for pid, x, y in ln.get("people") or []:
            people.setdefault(str(pid), []).append((x, y))
    goal, goal_label, robot, lacks = _trajectory_context(lines, world, len(human) > 0)
    if not paths:
        lacks.append("no planned rollouts in this run")
    res.paths += trajectory_figure(
        paths,
        out / "trajectories",
        human=human if len(human) else None,
        human_label=human_path_label(kind),
        obstacles=obstacles,
        people={k: np.asarray(v) for k, v in people.items()} or None,
        goal=goal,
        goal_label=goal_label,
        robot=robot,
        robot_label="robot (assumed still: no odometry)",
        notes=lacks,
        title=f"{name}: chosen rollouts every {cfg.rollout_every_s:g} s"
        + (f" vs {_whose(kind)} path" if len(human) else ""),
        formats=cfg.formats,
    )


def _export_velocities(
    run_dir: Path,
    lines: list[dict[str, Any]],
    metrics: dict[str, Any],
    cfg: FigureConfig,
    out: Path,
    res: ExportResult,
) -> None:
    """(v, ω) over time of each method's command and of the human's, where recorded."""
    from vilam_viz.figures.plots import velocity_figure

    kind = human_kind(metrics)
    name = metrics.get("name", run_dir.name)
    t0 = lines[0]["time_s"]
    times = np.array([ln["time_s"] - t0 for ln in lines])
    commands = {}
    for m in metrics.get("methods", []):
        c = np.full((len(lines), 2), np.nan)
        for i, ln in enumerate(lines):
            mm = (ln.get("methods") or {}).get(m)
            if mm:
                c[i] = mm["command"]
        commands[m] = c
    hum = np.array(
        [ln["human"] if ln.get("human") else [np.nan, np.nan] for ln in lines], dtype=np.float64
    )
    res.paths += velocity_figure(
        times,
        commands,
        out / "velocities",
        human=hum if np.isfinite(hum).any() else None,
        human_label=human_command_label(kind),
        title=f"{name}: commands of each method vs {_whose(kind)}",
        formats=cfg.formats,
    )


def _export_tables(run_dir: Path, metrics: dict[str, Any], out: Path, res: ExportResult) -> None:
    """The metrics table, and where the run has them the ablation rows (ViLAM vs its
    people-only target) and the history rows (vs no image history)."""
    from vilam_viz.figures.ablation import (
        ABLATION_COLUMNS,
        HISTORY_COLUMNS,
        run_ablation_rows,
        run_history_rows,
    )
    from vilam_viz.figures.tables import MetricColumn, MetricsTable, write_tables

    cols = [MetricColumn(k, label, hib, fmt) for k, label, hib, fmt in TABLE_COLUMNS]
    table = MetricsTable(metrics_rows(metrics), cols, group_key=None)
    caption = (
        f"Open-loop replay of {Path(str(metrics.get('recording', ''))).name}: mean per-frame "
        "errors of each method's command and chosen rollout against the human's"
    )
    res.paths += write_tables(table, out / "metrics_table", caption=caption)
    ablations = run_ablation_rows(run_dir, metrics)
    if ablations:
        res.paths += write_tables(
            MetricsTable(
                ablations,
                ABLATION_COLUMNS,
                row_key="row",
                group_key="ablation",
                group_header="Ablation",
            ),
            out / "ablation_table",
            caption=f"{caption}; ViLAM and its ablations, with each map's agreement with A_vlm "
            "and attention probe (mean map value on people, curbs/obstacles, elsewhere)",
        )
    history = run_history_rows(run_dir, metrics)
    if history:
        res.paths += write_tables(
            MetricsTable(history, HISTORY_COLUMNS, row_key="row", group_key=None),
            out / "history_table",
            caption="History dependence of ViLAM's map: held-out cos(map from the real history, "
            "map from the current frame repeated) from its distillation, and on this replay the "
            "cosine of its map with the no-history ablation's over the keyframes",
        )


def _trajectory_context(
    lines: list[dict[str, Any]], world: dict[str, Any], has_path: bool
) -> tuple[list[float] | None, str, list[float] | None, list[str]]:
    """(goal, its legend entry, the robot's assumed position or None, what the figure lacks)
    for the trajectories of a run: the recorded goal from world.json; without one and without
    odometry the frames' goal (robot frame = world frame, the robot assumed still at the
    origin); a goal that moves with the human ('future') is said, not drawn."""
    lacks: list[str] = []
    goal, label, robot = world.get("goal_world"), "goal (recorded)", None
    sources = {str(ln["goal_source"]) for ln in lines if ln.get("goal_source")}
    if not has_path:
        lacks.append("no human path in this recording (no odometry)")
        robot = [0.0, 0.0]
        if goal is None and lines and lines[0].get("goal") is not None:
            goal = list(lines[0]["goal"])[:2]
            label = {
                "ahead": f"goal (made up: {float(np.hypot(*goal)):g} m straight ahead)",
            }.get(next(iter(sources), ""), f"goal ({', '.join(sorted(sources))})")
    elif goal is None:
        lacks.append(
            f"goal per frame ({', '.join(sorted(sources)) or 'none'}): not drawn"
            if sources
            else "no goal in this recording"
        )
    if world.get("scenario") is None:
        lacks.append("no obstacles or people drawn: a real recording has no ground truth")
    return goal, label, robot, lacks


def _period(lines: list[dict[str, Any]]) -> float:
    if len(lines) < 2:
        return 0.1
    return float(np.median(np.diff([ln["time_s"] for ln in lines])))
