"""Figures and tables from a run directory, with no models: export and compare."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from tests.replay.conftest import Run
from vilam_viz.errors import ReplayError
from vilam_viz.replay.compare import agreement_rows, run_rows
from vilam_viz.replay.export import export_run, metrics_rows, pick_frames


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
    export_run(single_run.out, out_dir=tmp_path)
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
    single = [r for r in rows if r["run"].startswith("run (41 frames")]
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
