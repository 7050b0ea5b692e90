"""Figures and tables from a run directory, with no models: export and compare."""

from __future__ import annotations

import csv
import html
import io
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import matplotlib
import numpy as np
import pytest
import yaml

from tests.cli import inproc
from tests.replay.conftest import Run
from vilam_viz.errors import ReplayError
from vilam_viz.figures.compare import agreement_rows, run_rows, short_labels
from vilam_viz.figures.export import FigureConfig, export_run, metrics_rows, pick_frames
from vilam_viz.figures.style import method_color


def test_export_writes_every_figure_and_table(single_run: Run, tmp_path: Path) -> None:
    keys = json.loads((single_run.out / "metrics.json").read_text())["keyframes"]
    lone = next(f for f in range(6, 10) if f not in keys)  # neither every 0.5 s nor bookmarked
    near = min(keys, key=lambda k: (abs(k - lone), k))
    res = export_run(single_run.out, [lone, 10], out_dir=tmp_path)
    names = sorted(p.name for p in res.paths)
    figures = [
        f"{b}.{e}" for b in ("attention_grid", "trajectories", "velocities") for e in ("png", "pdf")
    ]
    assert names == sorted([*figures, "metrics_table.csv", "metrics_table.md", "metrics_table.tex"])
    for p in res.paths:
        data = p.read_bytes()
        if p.suffix == ".png":
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        if p.suffix == ".pdf":
            assert data[:5] == b"%PDF-"
    assert res.frames == [near, 10]  # `lone` has no keyframe: the nearest stored one
    assert any(f"frame {lone}:" in n and f"frame {near}" in n for n in res.notes)


def test_table_values_are_the_run_means(single_run: Run, tmp_path: Path) -> None:
    """The tables only: no figure file is written (`formats=[]`), since the test above checks
    the figures of the same run and the table values do not depend on them."""
    res = export_run(single_run.out, out_dir=tmp_path, cfg=FigureConfig(formats=[]))
    assert sorted(p.name for p in res.paths) == [
        "metrics_table.csv",
        "metrics_table.md",
        "metrics_table.tex",
    ]
    metrics = json.loads((single_run.out / "metrics.json").read_text())
    rows = list(csv.DictReader(io.StringIO((tmp_path / "metrics_table.csv").read_text())))
    assert [r["method"] for r in rows] == metrics["methods"]
    for r in rows:
        m = r["method"]
        assert np.isclose(float(r["dv"]), metrics["summary"][f"{m}/dv"]["mean"])
        assert np.isclose(float(r["frechet"]), metrics["summary"][f"{m}/frechet"]["mean"])
        assert np.isclose(float(r["frechet_median"]), metrics["summary"][f"{m}/frechet"]["median"])
    md = (tmp_path / "metrics_table.md").read_text()
    assert "| ViLAM |" in md and "**" in md
    assert all(line.count("|") == md.splitlines()[0].count("|") for line in md.splitlines())
    tex = (tmp_path / "metrics_table.tex").read_text()
    assert r"\begin{tabular}" in tex and r"\caption{" in tex


def test_pick_frames_default_and_snapping() -> None:
    assert pick_frames(None, [0, 5, 10, 15, 20, 25], 3) == ([0, 10, 25], [])
    frames, notes = pick_frames([12, 24], [0, 5, 10, 15, 20, 25])
    assert frames == [10, 25] and len(notes) == 2
    assert pick_frames([3], []) == ([], ["no keyframes stored in this run; attention grid skipped"])


def test_export_of_a_non_run_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ReplayError, match="not a replay run directory"):
        export_run(tmp_path)
    (tmp_path / "metrics.json").write_text("{broken")
    with pytest.raises(ReplayError, match="unreadable metrics"):
        export_run(tmp_path)


def test_compare_rows_per_run_and_method(single_run: Run, variant_run: Run) -> None:
    rows = run_rows([single_run.out, variant_run.out])
    label = short_labels([single_run.out, variant_run.out])[0]  # the runs table says which
    single = [r for r in rows if r["run"] == label]
    assert [r["method"] for r in single] == json.loads(
        (single_run.out / "metrics.json").read_text()
    )["methods"]
    assert any(r["method"] == "vilam_no_history" for r in rows)
    m = metrics_rows(json.loads((variant_run.out / "metrics.json").read_text()))
    assert {r["method"] for r in m} >= {"vilam", "vilam_no_history"}
    agree = agreement_rows([single_run.out])
    assert {a["pair"] for a in agree} == {"vilam_vs_vlm", "vilam_vs_teacher", "teacher_vs_vlm"}
    assert all(0 <= a["cosine"] <= 1 for a in agree)


def _has_vulkan() -> bool:
    dirs = [Path("/usr/share/vulkan/icd.d"), Path("/etc/vulkan/icd.d")]
    return any(d.is_dir() and any(d.glob("*.json")) for d in dirs)


@pytest.mark.slow
@pytest.mark.skipif(not _has_vulkan(), reason="no Vulkan driver for the headless Rerun viewer")
def test_viewer_screenshot_of_a_frame(single_run: Run, tmp_path: Path) -> None:
    from vilam_viz.viz.screenshot import viewer_screenshot

    png = viewer_screenshot(single_run.out / "replay.rrd", tmp_path / "shot.png", 20, settle_s=2.0)
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width = int.from_bytes(data[16:20], "big")
    assert width >= 1000 and len(data) > 100_000  # a rendered viewer, not an empty window


def test_screenshot_of_a_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    from vilam_viz.viz.screenshot import viewer_screenshot

    with pytest.raises(ReplayError, match="no such recording"):
        viewer_screenshot(tmp_path / "none.rrd", tmp_path / "x.png", 0)


def _svg_text(path: Path) -> str:
    return html.unescape(path.read_text(encoding="utf-8"))


def _pixels(png: Path, rgb: tuple[int, int, int], tol: int) -> int:
    img = cv2.imread(str(png))
    assert img is not None
    return int((np.abs(img[..., ::-1].astype(int) - np.asarray(rgb)).max(axis=-1) <= tol).sum())


def test_synthetic_figures_name_the_expert_and_the_oracle(single_run: Run, tmp_path: Path) -> None:
    """A synthetic run's human is the simulator's expert, its VLM target the oracle: the figures
    say so, draw the expert's path (black) and raise no library warning."""
    with warnings.catch_warnings(), matplotlib.rc_context({"svg.fonttype": "none"}):
        warnings.simplefilter("error")
        export_run(single_run.out, out_dir=tmp_path, cfg=FigureConfig(formats=["png", "svg"]))
    traj = _svg_text(tmp_path / "trajectories.svg")
    assert "expert's path (the simulator's driver)" in traj and "human (recorded)" not in traj
    assert "vs the expert's path" in traj and "(chosen rollouts)" in traj
    assert "expert's command (the simulator's driver)" in _svg_text(tmp_path / "velocities.svg")
    grid = _svg_text(tmp_path / "attention_grid.svg")
    oracle = yaml.safe_load((single_run.out / "config.yaml").read_text())["vlm"]["oracle"]["model"]
    assert f"{oracle} (oracle)" in grid and "attention 0-1" in grid
    assert _pixels(tmp_path / "trajectories.png", (0, 0, 0), 40) > 500  # the expert's line


def test_spot_bag_figures_draw_goal_and_rollouts_and_say_what_is_missing(
    realbags: Path, tmp_path: Path
) -> None:
    """The real Spot bag (one image, no odometry, no scan): replay then export as a user does.
    The trajectory figure draws the made-up goal and the planned rollouts from the robot's
    assumed pose, says there is no human path, and the console has no library warning. The
    replay that makes the run runs in-process (`tests.cli.inproc.run`); the export, whose
    console is checked for warnings, is a process of its own as a user's would be."""
    bag = realbags / "cv_image_transport/test/data/compressed.bag"
    run = tmp_path / "spot"
    made = inproc.run("replay", str(bag), "--out", str(run), "--no-rrd")
    assert made.rc == 0, made.err
    rc = tmp_path / "mplrc"
    rc.mkdir()
    (rc / "matplotlibrc").write_text("svg.fonttype: none\n")  # text stays text in the SVG
    r = subprocess.run(
        [sys.executable, "-m", "vilam_viz", "export", str(run), "--set", "formats=[png,svg]"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MPLBACKEND": "Agg", "MATPLOTLIBRC": str(rc)},
    )
    assert r.returncode == 0, r.stderr
    assert "Warning" not in r.stderr and "No artists" not in r.stderr, r.stderr
    figs = run / "figures"
    text = _svg_text(figs / "trajectories.svg")
    for want in (
        "no human path in this recording (no odometry)",
        "goal (made up: 3 m straight ahead)",
        "robot (assumed still: no odometry)",
        "DWA (LiDAR) (chosen rollouts)",
        "ViLAM (chosen rollouts)",
        "a real recording has no ground truth",
    ):
        assert want in text, want
    assert "human (recorded)" not in text
    png = figs / "trajectories.png"
    assert _pixels(png, (255, 215, 0), 10) > 30  # the goal's gold star
    assert _pixels(png, method_color("dwa_lidar"), 12) > 30  # DWA's rollout, 0.9 m ahead
