"""The blueprint is built from the run's contents and embedded; ablations merge on one timeline."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from tests.viz.rrd import RERUN, blueprint_views, entity_paths, rows, verify
from vilam_viz.viz import CameraPanel, RrdSink, RunContents, build_blueprint, log_scalar
from vilam_viz.viz.blueprint import LEGEND_HEADROOM


def _views(bp: rrb.Blueprint) -> list:
    out = []

    def walk(node: object) -> None:
        if isinstance(node, rrb.View):
            out.append(node)
        for child in getattr(node, "contents", []) or []:
            if not isinstance(child, str):
                walk(child)

    walk(bp.root_container)
    return out


def test_single_run_layout() -> None:
    bp = build_blueprint(RunContents(world_center=(5.0, 0.0)))
    views = _views(bp)
    cams = [v for v in views if isinstance(v, rrb.Spatial2DView)]
    assert len(cams) == 3
    assert [v.origin for v in cams] == ["/camera"] * 3
    contents = [str(v.contents) for v in cams]
    assert "/camera/attention/teacher" in contents[0] and "/camera/plan/vanp/**" in contents[0]
    assert "/camera/attention/vlm" in contents[1] and "/camera/attention/vilam" in contents[2]
    assert sum(isinstance(v, rrb.Spatial3DView) for v in views) == 1
    series = [v for v in views if isinstance(v, rrb.TimeSeriesView)]
    assert len(series) == 7  # v, ω, error, agreement, cost, latency, attention probe
    probe = next(v for v in series if v.name == "attention probe")
    assert "/plots/probe/**" in str(probe.contents)
    assert sum(isinstance(v, rrb.TextDocumentView) for v in views) == 1
    assert sum(isinstance(v, rrb.TextLogView) for v in views) == 1


def test_ablation_layout_and_merge(tmp_path: Path) -> None:
    contents = RunContents(
        panels=(CameraPanel("vilam", "vilam"),), methods=("vilam",), variants=("full", "no_history")
    )
    bp = build_blueprint(contents)
    views = _views(bp)
    cams = [v for v in views if isinstance(v, rrb.Spatial2DView)]
    assert [v.origin for v in cams] == ["/runs/full/camera", "/runs/no_history/camera"]
    v_view = next(v for v in views if isinstance(v, rrb.TimeSeriesView) and v.name == "v (m/s)")
    assert "/runs/full/plots/v/**" in str(v_view.contents) and "/runs/no_history/plots/v/**" in str(
        v_view.contents
    )
    files = []
    for variant in contents.variants:
        f = tmp_path / f"{variant}.rrd"
        with RrdSink(f, recording_id="ablation", prefix=f"/runs/{variant}", blueprint=bp) as sink:
            for k in range(3):
                sink.set_time(k, k)
                log_scalar(sink.rec, sink.paths.plot_v("vilam"), 0.1 * k)
        files.append(f)
    merged = tmp_path / "all.rrd"
    r = subprocess.run(
        [str(RERUN), "rrd", "merge", *map(str, files), "-o", str(merged)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert verify(merged).returncode == 0
    assert len(RrdReader(str(merged)).recordings()) == 1  # one recording, one shared timeline
    assert {"/runs/full/plots/v/vilam", "/runs/no_history/plots/v/vilam"} <= entity_paths(merged)
    assert rows(merged, "/runs/no_history/plots/v/vilam")["frame"] == [0, 1, 2]


def test_more_than_two_variants_use_tabs_and_blueprint_can_be_sent_late(tmp_path: Path) -> None:
    bp = build_blueprint(RunContents(variants=("a", "b", "c"), has_world=False))
    assert not any(isinstance(v, rrb.Spatial3DView) for v in _views(bp))
    f = tmp_path / "late.rrd"
    with RrdSink(f) as sink:
        sink.set_time(0, 0)
        log_scalar(sink.rec, "/plots/v/human", 1.0)
        sink.send_blueprint(bp)
    assert len(RrdReader(str(f)).blueprints()) == 1


def _written(tmp_path: Path, contents: RunContents) -> list[dict]:
    """The blueprint of `contents` embedded in a real .rrd, read back view by view."""
    f = tmp_path / "layout.rrd"
    with RrdSink(f, blueprint=build_blueprint(contents)) as sink:
        sink.set_time(0, 0)
        log_scalar(sink.rec, "/plots/v/human", 1.0)
    (views,) = blueprint_views(f)
    return list(views.values())


def _straight_down(view: dict) -> tuple[float, float, float]:
    """(x, y, height) of a top-down eye, checking it looks straight down with x up the screen."""
    x, y, z = view["EyeControls3D:position"]
    assert view["EyeControls3D:look_target"] == [x, y, 0.0] and z > 0
    assert view["EyeControls3D:eye_up"] == [1.0, 0.0, 0.0]
    assert view["EyeControls3D:spin_speed"] == 0.0
    return x, y, z


def test_top_down_always_has_a_fixed_eye_looking_down(tmp_path: Path) -> None:
    """Without a centre (a run that has not moved yet, or has no odometry) the top-down view
    still looks straight down, on the origin, instead of the viewer's perspective guess."""
    (top,) = [v for v in _written(tmp_path, RunContents()) if v["class"] == "3D"]
    assert top["name"] == "top-down"
    assert _straight_down(top) == (0.0, 0.0, 25.0)
    (top,) = [
        v
        for v in _written(tmp_path, RunContents(world_center=(5.0, -2.0), world_height=12.0))
        if v["class"] == "3D"
    ]
    assert _straight_down(top) == (5.0, -2.0, 12.0)


def test_plot_legends_sit_off_the_data(tmp_path: Path) -> None:
    """The v plot keeps its legend in the top-right corner above a headroom over the robot's top
    speed (no command reaches it); ω and the errors, whose lines would sit under it, hide it."""
    views = {v["name"]: v for v in _written(tmp_path, RunContents(v_range=(0.0, 1.2)))}
    v = views["v (m/s)"]
    assert v["PlotLegend:visible"] is True and v["PlotLegend:corner"] == 2  # RightTop
    lo, hi = v["ScalarAxis:range"]
    assert lo < 0.0 and hi == pytest.approx(1.2 + LEGEND_HEADROOM * 1.2)
    assert views["ω (rad/s) · colours as in v"]["PlotLegend:visible"] is False
    errors = next(x for n, x in views.items() if n.startswith("error vs human"))
    assert errors["PlotLegend:visible"] is False
