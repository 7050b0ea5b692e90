"""The annotate runner on hand-made frames: time grid, oracle annotations, settings guard."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from vilam_viz.errors import VlmError
from vilam_viz.recording.frame import Frame
from vilam_viz.vlm.annotate import OracleAnnotator, annotate_frames, select_frames
from vilam_viz.vlm.cache import AnnotationCache, AnnotationStore
from vilam_viz.vlm.config import VlmConfig
from vilam_viz.vlm.oracle import oracle_scores

Frames = Callable[..., list[Frame]]


def test_grid_selection_is_drift_free(frames: Frames) -> None:
    picked = [f.stamp_ns for f in select_frames(frames(40, dt_s=0.1), 0.25)]
    t0 = 1_000_000_000
    # 10 Hz frames on a 4 Hz grid: the first frame in each 0.25 s bin, 16 over 3.9 s
    assert [(t - t0) // 250_000_000 for t in picked] == list(range(16))


def test_oracle_annotations_are_the_oracle_scores(frames: Frames, tmp_path: Path) -> None:
    cfg = VlmConfig()
    fs = frames(10, dt_s=0.25)
    with AnnotationCache(tmp_path / "a.jsonl") as cache:
        stats = annotate_frames(fs, "rec-a", OracleAnnotator(cfg), cache, 0.25)
    assert (stats.done, stats.failed, stats.requests) == (10, 0, 0)
    store = AnnotationStore.load(tmp_path / "a.jsonl")
    for f in fs:
        held = store.lookup("rec-a", f.stamp_ns, model="oracle-gt-v1")
        assert held is not None and held.age_ns == 0
        assert held.annotation.source == "oracle" and "not a VLM" in held.annotation.reasoning
        assert f.ground_truth is not None
        assert held.annotation.scores == oracle_scores(f.ground_truth, cfg.frontiers, cfg.oracle)
    # the person in the hand-made frames walks from the left frontier into the centre
    first = store.lookup("rec-a", fs[0].stamp_ns)
    assert first is not None and first.annotation.scores is not None
    assert first.annotation.scores.left > first.annotation.scores.right


def test_other_settings_are_not_mixed_into_one_cache(frames: Frames, tmp_path: Path) -> None:
    out = tmp_path / "a.jsonl"
    with AnnotationCache(out) as cache:
        annotate_frames(frames(3), "rec-a", OracleAnnotator(VlmConfig()), cache, 0.1)
    longer = VlmConfig.model_validate({"frontiers": {"horizon_s": 6.0}})
    with AnnotationCache(out) as cache, pytest.raises(VlmError, match="other settings"):
        annotate_frames(frames(3), "rec-a", OracleAnnotator(longer), cache, 0.1)


def test_oracle_needs_ground_truth(frames: Frames, tmp_path: Path) -> None:
    fs = [replace(f, ground_truth=None) for f in frames(2)]
    with (
        AnnotationCache(tmp_path / "a.jsonl") as cache,
        pytest.raises(VlmError, match="no ground truth"),
    ):
        annotate_frames(fs, "rec-a", OracleAnnotator(VlmConfig()), cache, 0.1)
    assert not (tmp_path / "a.jsonl").exists()  # refused before any line: no file left
