"""Time series, bookmarks and the summary panel read back from the .rrd."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.viz.rrd import entity_paths, rows, verify
from vilam_viz.metrics.summary import FrameTable
from vilam_viz.types import Twist2D
from vilam_viz.viz import (
    RrdSink,
    RunContents,
    log_agreement,
    log_bookmark,
    log_bookmarks,
    log_commands,
    log_cost_terms,
    log_errors,
    log_latency,
    log_series_styles,
    log_summary,
    summary_markdown,
)

T0 = 1_700_000_000_000_000_000


def test_series_bookmarks_and_summary(tmp_path: Path) -> None:
    contents = RunContents(methods=("dwa_lidar", "vilam"))
    out = tmp_path / "p.rrd"
    table = FrameTable()
    n = 20
    with RrdSink(out) as sink:
        p = sink.paths
        log_series_styles(sink.rec, p, contents)
        for k in range(n):
            stamp = T0 + k * 50_000_000
            sink.set_time(k, stamp)
            cmd = {
                "dwa_lidar": Twist2D(0.5, 0.1 * k),
                "vilam": None if k == 3 else Twist2D(0.4, -0.1),
            }
            log_commands(sink.rec, p, cmd, human=Twist2D(0.45, 0.0))
            log_cost_terms(sink.rec, p, "vilam", {"goal": 1.0 + k, "social": None})
            dw = abs(0.1 * k)
            log_errors(sink.rec, p, "dwa_lidar", {"dv": 0.05, "dw": dw, "frechet": float("nan")})
            log_agreement(sink.rec, p, "vilam_vs_vlm", {"cosine": 0.9, "ssim": 0.5 + 0.01 * k})
            log_latency(sink.rec, p, {"total": 30.0 + k})
            table.add(k, stamp, {"dwa_lidar/dw": dw})
            if k == 11:
                log_bookmark(sink.rec, p.bookmarks, "every candidate inadmissible (dwa_lidar)")
        marks = table.bookmarks([("dwa_lidar/dw", "command_disagreement", 1.5)], k=3)
        log_bookmarks(sink.rec, p.bookmarks, marks)
        summary = table.summarize(k=3)
        md = summary_markdown(
            summary, title="demo (synthetic scenario, ground-truth oracle as VLM)"
        )
        log_summary(sink.rec, p.summary, md)
    assert verify(out).returncode == 0

    v = rows(out, "/plots/v/dwa_lidar")
    assert v["frame"] == list(range(n)) and v["Scalars:scalars"][4] == [0.5]
    w = rows(out, "/plots/w/dwa_lidar")
    np.testing.assert_allclose([x[0] for x in w["Scalars:scalars"]], 0.1 * np.arange(n))
    assert rows(out, "/plots/v/vilam")["frame"] == [
        k for k in range(n) if k != 3
    ]  # gap, not a zero
    assert rows(out, "/plots/v/human")["frame"] == list(range(n))
    assert "/plots/cost/vilam/social" not in {
        e for e in entity_paths(out) if rows(out, e).get("frame")
    }
    assert "/plots/error/dwa_lidar/frechet" in entity_paths(out)  # styled, but no NaN rows
    assert rows(out, "/plots/error/dwa_lidar/frechet") == {}
    assert rows(out, "/plots/latency/total")["Scalars:scalars"][-1] == [49.0]
    style = rows(out, "/plots/v/human", static=True)
    assert style["SeriesLines:names"] == [["human (recorded)"]]
    assert rows(out, "/plots/agreement/vilam_vs_vlm/ssim", static=True)["SeriesLines:names"] == [
        ["vilam_vs_vlm ssim"]
    ]

    bm = rows(out, "/bookmarks")
    assert bm["frame"] == [11, 17, 18, 19]
    assert bm["ros_time"][1] == T0 + 17 * 50_000_000
    assert "frame 19" in bm["TextLog:text"][3][0] and bm["TextLog:level"][3] == ["WARN"]
    doc = rows(out, "/summary", static=True)["TextDocument:text"][0][0]
    assert "ground-truth oracle" in doc and "| dwa_lidar/dw |" in doc
    assert f"{summary['dwa_lidar/dw']['mean']:.4g}" in doc
    json.dumps([m.to_dict() for m in marks])


def test_summary_markdown_handles_missing_values() -> None:
    md = summary_markdown({"x": {"mean": None, "median": None, "worst": []}}, notes=["synthetic"])
    assert "| x | – | – | – | – |" in md and "- synthetic" in md


def test_run_contents_rejects_bad_names() -> None:
    with pytest.raises(ValueError):
        RunContents(methods=("a/b",))
