"""The viewer layout, built in one function from what the run contains (camera views, top-down
world, time series, text; one camera row per `/runs/<variant>/`), embedded in the file."""

from __future__ import annotations

import rerun.blueprint as rrb

from vilam_viz.figures.style import map_label, method_label
from vilam_viz.viz.contents import CameraPanel, RunContents
from vilam_viz.viz.paths import FRAME_TIMELINE, EntityPaths

__all__ = ["LEGEND_HEADROOM", "build_blueprint", "camera_view", "top_down_eye"]


def camera_view(
    paths: EntityPaths, panel: CameraPanel, name: str | None = None
) -> rrb.Spatial2DView:
    """The image with one map and one planner's candidates (plus the human's future path)."""
    contents = [
        f"+ {paths.camera_image}",
        f"+ {paths.attention(panel.map_key)}",
        f"+ {paths.camera_human_future}",
    ]
    if panel.method is not None:
        contents.append(f"+ {paths.camera_plan(panel.method)}/**")
    return rrb.Spatial2DView(
        name=name or panel_title(panel), origin=paths.camera, contents=contents
    )


def panel_title(panel: CameraPanel) -> str:
    """What a camera panel shows, said in full: whose map, and which planner's candidates."""
    if panel.title:
        return panel.title
    if panel.method:
        return f"{map_label(panel.map_key)} map · {method_label(panel.method)} candidates"
    return f"{map_label(panel.map_key)} map (no candidates)"


def _series(
    name: str,
    plots: list[str],
    *,
    legend: bool = True,
    y_range: tuple[float, float] | None = None,
) -> rrb.TimeSeriesView:
    """A time-series view of `plots`; its legend in the top-right corner, or hidden (then a
    line's name shows when the pointer is on it)."""
    return rrb.TimeSeriesView(
        name=name,
        origin="/",
        contents=[f"+ {p}/**" for p in plots],
        plot_legend=rrb.PlotLegend(corner="RightTop", visible=legend),
        axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range),
    )


# the v plot's headroom above the robot's top speed, as a share of its speed range: the legend
# (one line per method and the human) sits there, above every command
LEGEND_HEADROOM = 0.75


def top_down_eye(contents: RunContents) -> rrb.EyeControls3D:
    """Looking straight down (x up the screen) on the run's area from `world_height`: on the
    driven path at the end of a run, on the origin (where a run without odometry assumes the
    robot) before. Rerun 0.41 draws the world's 3D archetypes only in a 3D view, so the
    top-down view is a 3D view with this fixed eye, never the viewer's own perspective guess."""
    cx, cy = contents.world_center or (0.0, 0.0)
    return rrb.EyeControls3D(
        kind="Orbital",
        position=[cx, cy, contents.world_height],
        look_target=[cx, cy, 0.0],
        eye_up=[1.0, 0.0, 0.0],
        spin_speed=0.0,
    )


def build_blueprint(contents: RunContents) -> rrb.Blueprint:
    """The default layout for a run (or an ablation set) described by `contents`."""
    variants: list[str | None] = [*contents.variants] or [None]
    all_paths = [(v, EntityPaths.for_variant(v)) for v in variants]

    rows: list[rrb.Container] = []
    camera_rows: list[rrb.Container] = []
    for variant, paths in all_paths:
        views = [
            camera_view(
                paths,
                panel,
                f"{variant}: {panel_title(panel)}" if variant else None,
            )
            for panel in contents.panels
        ]
        if views:
            camera_rows.append(rrb.Horizontal(*views, name=variant or "camera"))
    if len(camera_rows) > 2:
        rows.append(rrb.Tabs(*camera_rows, name="camera"))
    elif camera_rows:
        rows.extend(camera_rows)

    lower: list[rrb.Container | rrb.View] = []
    if contents.has_world:
        lower.append(
            rrb.Spatial3DView(
                name="top-down",
                origin="/",
                contents=[f"+ {p.world}/**" for _, p in all_paths],
                eye_controls=top_down_eye(contents),
            )
        )
    plots = [p.plots for _, p in all_paths]
    v_lo, v_hi = contents.v_range
    span = max(v_hi - v_lo, 1e-3)
    lower.append(
        rrb.Vertical(
            _series(
                "v (m/s)",
                [f"{p}/v" for p in plots],
                y_range=(v_lo - 0.05 * span, v_hi + LEGEND_HEADROOM * span),
            ),
            _series("ω (rad/s) · colours as in v", [f"{p}/w" for p in plots], legend=False),
        )
    )
    lower.append(
        rrb.Tabs(
            _series(
                "error vs human · point at a line for its name",
                [f"{p}/error" for p in plots],
                legend=False,
            ),
            _series("attention agreement", [f"{p}/agreement" for p in plots]),
            _series("cost of chosen", [f"{p}/cost" for p in plots]),
            _series("latency (ms)", [f"{p}/latency" for p in plots]),
            _series("attention probe", [f"{p}/probe" for p in plots]),
        )
    )
    texts: list[rrb.View] = []
    for variant, paths in all_paths:
        suffix = f" ({variant})" if variant else ""
        texts.append(rrb.TextDocumentView(name=f"summary{suffix}", origin=paths.summary))
        texts.append(rrb.TextLogView(name=f"bookmarks{suffix}", origin=paths.bookmarks))
    lower.append(rrb.Tabs(*texts))
    shares = ([3] if contents.has_world else []) + [3, 3, 2]
    rows.append(rrb.Horizontal(*lower, column_shares=shares))

    row_shares = [3] * (len(rows) - 1) + [2]
    return rrb.Blueprint(
        rrb.Vertical(*rows, row_shares=row_shares) if len(rows) > 1 else rows[0],
        rrb.TimePanel(timeline=FRAME_TIMELINE, state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )
