"""metrics.json agrees with the per-frame values; per-frame metrics are what their definitions say."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from tests.replay.conftest import Run
from vilam_viz.config import load_config
from vilam_viz.figures.export import FigureConfig, export_run
from vilam_viz.metrics import command_error, discrete_frechet, human_future_path
from vilam_viz.planning import load_planner_config
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.results import read_frames, read_keyframe


def test_summary_matches_the_per_frame_values(single_run: Run) -> None:
    metrics = json.loads((single_run.out / "metrics.json").read_text())
    lines = read_frames(single_run.out)
    assert metrics["frames"] == len(lines) == 41
    assert metrics["status"] == "complete"
    checked = 0
    for key in (
        "vilam/dv",
        "vanp/frechet",
        "dwa_lidar/dw",
        "agreement/vilam_vs_vlm/cosine",
        "latency/total",
    ):
        vals = np.array([ln["metrics"].get(key) for ln in lines], dtype=float)
        ok = np.isfinite(vals)
        s = metrics["summary"][key]
        assert s["count"] == ok.sum()
        assert np.isclose(s["mean"], vals[ok].mean())
        assert np.isclose(s["median"], np.median(vals[ok]))
        worst = s["worst"][0]
        low_is_bad = key.endswith("cosine")
        i = int(np.nanargmin(vals) if low_is_bad else np.nanargmax(vals))
        assert np.isclose(worst["value"], vals[i])
        assert worst["frame"] == lines[i]["frame"]
        assert np.isclose(worst["time_s"], lines[i]["time_s"])
        checked += 1
    assert checked == 5


def test_per_frame_metrics_follow_their_definitions(single_run: Run) -> None:
    """|Δv|, |Δω| against the human's command; Fréchet of the chosen rollout against where the
    recorded robot went over the same times, from the whole recording's poses."""
    res = single_run.results
    stamps = np.array([r.stamp_ns for r in res])
    poses = np.array([tuple(r.pose) for r in res])
    for r in (res[3], res[20], res[39]):
        for m in ("dwa_lidar", "vilam"):
            mf = r.methods[m]
            assert mf is not None and r.human is not None
            dv, dw = command_error(mf.command, r.human)
            assert (mf.dv, mf.dw) == (dv, dw)
            human = human_future_path(stamps, poses, r.stamp_ns, mf.times)
            assert mf.rollout is not None
            n = min(len(human), len(mf.rollout))
            want = discrete_frechet(mf.rollout[:n, :2], human[:n]) if n >= 2 else None
            if want is None:
                assert mf.frechet is None
            else:
                assert np.isclose(mf.frechet, want)
            assert r.columns[f"{m}/cmd_error"] == dv + dw
    # near the end the future is cut: the last frame has no future, no Fréchet
    assert res[-1].methods["vilam"].frechet is None
    assert len(res[-1].human_future) == 0


def test_bookmarks_point_at_frames_and_times(single_run: Run) -> None:
    metrics = json.loads((single_run.out / "metrics.json").read_text())
    lines = {ln["frame"]: ln for ln in read_frames(single_run.out)}
    marks = metrics["bookmarks"]
    kinds = {b["kind"] for b in marks}
    assert "command_disagreement" in kinds
    for b in marks:
        ln = lines[b["frame"]]
        assert b["stamp_ns"] == ln["stamp_ns"]
        assert np.isclose(b["time_s"], ln["time_s"])
        if b["kind"] == "command_disagreement":
            assert np.isclose(ln["metrics"][b["metric"]], b["value"])
            assert b["value"] > 0.2  # bookmarks.command_threshold
        if b["kind"] == "student_missed_target":
            assert b["value"] > 0.5


def test_resolved_config_beside_the_metrics(single_run: Run) -> None:
    cfg = load_config(ReplayConfig, single_run.out / "config.yaml")
    assert cfg.name == "test" and cfg.vlm.source == "oracle"
    raw = yaml.safe_load((single_run.out / "config.yaml").read_text())
    social = load_planner_config("social").weights.soc  # presets resolved
    assert raw["methods"]["planners"]["social"]["weights"]["soc"] == social


def test_keyframes_keep_image_and_maps(single_run: Run) -> None:
    metrics = json.loads((single_run.out / "metrics.json").read_text())
    marks = {b["frame"] for b in metrics["bookmarks"]}
    keys = metrics["keyframes"]
    every = set(range(0, metrics["frames"], 5))  # every 0.5 s at 10 Hz
    assert every <= set(keys) <= every | marks  # and the bookmarked frames
    img, maps, _ = read_keyframe(single_run.out, 10)
    assert img.shape == (480, 640, 3)
    r = single_run.results[10]
    assert set(maps) == {"teacher", "vilam", "vlm"}
    for k in ("teacher", "vilam"):
        np.testing.assert_array_equal(maps[k], r.step.maps[k])
    assert r.step.vlm is not None
    np.testing.assert_allclose(maps["vlm"], r.step.vlm.map)


def test_every_bookmarked_frame_keeps_its_keyframe(single_run: Run, tmp_path: Path) -> None:
    """Bookmarks are chosen when the run ends; their frames are kept as keyframes anyway, so
    `export --frames F` of a bookmarked frame draws that frame (not the nearest 0.5 s one)."""
    metrics = json.loads((single_run.out / "metrics.json").read_text())
    marks = {b["frame"] for b in metrics["bookmarks"]}
    off_schedule = sorted(f for f in marks if f % 5)
    assert off_schedule, "the fixture run should bookmark a frame between the 0.5 s keyframes"
    keys = metrics["keyframes"]
    assert keys == sorted(keys) and marks <= set(keys)
    on_disk = sorted(int(p.stem) for p in (single_run.out / "keyframes").glob("*.npz"))
    assert on_disk == keys  # nothing held back, nothing extra (no unbookmarked candidates)
    assert set(keys) == marks | set(range(0, metrics["frames"], 5))  # every 0.5 s + bookmarks
    f = off_schedule[0]
    img, maps, _ = read_keyframe(single_run.out, f)
    assert img.shape == (480, 640, 3)
    r = single_run.results[f]
    np.testing.assert_array_equal(maps["vilam"], r.step.maps["vilam"])
    res = export_run(single_run.out, [f], out_dir=tmp_path, cfg=FigureConfig(formats=["png"]))
    assert res.frames == [f] and not any("no keyframe stored" in n for n in res.notes)
