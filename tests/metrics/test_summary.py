"""Per-frame tables, their summaries (mean, median, worst frames) and bookmarks."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vilam_viz.metrics.summary import FrameTable, json_safe, summarize_series, worse_direction


def table() -> FrameTable:
    t = FrameTable()
    rng = np.random.default_rng(0)
    for i in range(50):
        vals: dict[str, float | None] = {
            "vilam/dw": float(rng.random()),
            "agreement/vilam_vlm/ssim": float(rng.random()),
        }
        if i >= 10:
            vals["late"] = float(i)
        if i == 7:
            vals["vilam/dw"] = None
        t.add(i, 1_000_000_000 + i * 50_000_000, vals)
    return t


def test_summary_values_and_worst_frames() -> None:
    t = table()
    s = t.summarize(k=3)
    dw = t.column("vilam/dw")
    ok = dw[np.isfinite(dw)]
    assert s["vilam/dw"]["count"] == 49 and s["vilam/dw"]["missing"] == 1
    assert s["vilam/dw"]["mean"] == pytest.approx(ok.mean())
    assert s["vilam/dw"]["median"] == pytest.approx(np.median(ok))
    worst = s["vilam/dw"]["worst"]
    assert [w["value"] for w in worst] == sorted(ok, reverse=True)[:3]
    assert all(w["time_s"] == pytest.approx(w["frame"] * 0.05) for w in worst)
    # agreement: the worst frames are the lowest
    ssim_worst = s["agreement/vilam_vlm/ssim"]["worst"]
    assert ssim_worst[0]["value"] == pytest.approx(t.column("agreement/vilam_vlm/ssim").min())
    assert s["late"]["count"] == 40 and s["late"]["min"] == 10.0
    json.dumps(s, allow_nan=False)


def test_rows_set_and_bookmarks() -> None:
    t = table()
    t.set(3, "frechet/vilam", 2.5)
    t.set(5, "frechet/vilam", 0.1)
    rows = list(t.rows())
    assert rows[3]["frechet/vilam"] == 2.5 and rows[4]["frechet/vilam"] is None
    with pytest.raises(KeyError):
        t.set(999, "x", 1.0)
    marks = t.bookmarks(
        [("frechet/vilam", "far_from_human", 1.0), ("vilam/dw", "command_disagreement", None)], k=2
    )
    kinds = [(b.kind, b.frame) for b in marks]
    assert ("far_from_human", 3) in kinds and ("far_from_human", 5) not in kinds  # below threshold
    assert sum(b.kind == "command_disagreement" for b in marks) == 2
    assert [b.frame for b in marks] == sorted(b.frame for b in marks)
    assert "frame 3" in next(b.text for b in marks if b.frame == 3)
    json.dumps([b.to_dict() for b in marks], allow_nan=False)


def test_empty_and_json_safe() -> None:
    s = summarize_series(np.array([np.nan]), np.array([0]), np.array([0]))
    assert s["mean"] is None and s["worst"] == []
    assert json_safe({"a": np.float32(np.inf), "b": np.arange(2), "c": np.bool_(True)}) == {
        "a": None,
        "b": [0, 1],
        "c": True,
    }
    # plain types take the fast path: the same values as numpy's and the generic path's
    plain = {"f": 0.25, "nan": float("nan"), "inf": -float("inf"), "i": 3, "s": "x", "n": None}
    got = json_safe({**plain, "l": [1.5, float("nan"), [2, None]], "t": (0.5, np.float64(2.0))})
    assert got == {
        "f": 0.25, "nan": None, "inf": None, "i": 3, "s": "x", "n": None,
        "l": [1.5, None, [2, None]], "t": [0.5, 2.0],
    }  # fmt: skip
    assert json_safe(True) is True and type(json_safe(np.float64(0.5))) is float
    assert worse_direction("x/cosine") == "low" and worse_direction("x/dv") == "high"
    assert worse_direction("x/dv", {"x/dv": "low"}) == "low"


def test_metrics_and_figures_do_not_import_rerun() -> None:
    code = (
        "import sys, vilam_viz.metrics, vilam_viz.figures, vilam_viz.figures.tables, vilam_viz.figures.plots;"
        "assert 'rerun' not in sys.modules, 'rerun imported';"
        "assert 'torch' not in sys.modules, 'torch imported'"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
