"""What a finished run is, read back: whose path the human is and where the VLM target came from
(an oracle, or a real VLM's model read from the run's config or its annotation file)."""

from __future__ import annotations

from pathlib import Path

from vilam_viz.replay.describe import (
    human_kind,
    human_path_label,
    read_run_config,
    vlm_target_source,
)
from vilam_viz.vlm.cache import Annotation, AnnotationCache
from vilam_viz.vlm.frontiers import FrontierScores


def test_the_human_is_named_from_the_runs_note() -> None:
    def kind(note: str | None) -> str:
        return human_kind({"notes": [] if note is None else ["recording: x", note]})

    assert kind("human: the recorded command, here the simulator's EXPERT driver") == "expert"
    assert kind("human: the recorded teleoperation command on /joy") == "teleoperator"
    assert kind("human: DERIVED /odom (no command topic in the recording)") == "derived"
    assert kind("human: NONE (no command topic, no odometry)") == "none"
    assert kind(None) == "unknown"
    assert human_path_label("expert") == "expert's path (the simulator's driver)"
    assert "recorded odometry" in human_path_label("teleoperator")


def test_the_vlm_targets_source(tmp_path: Path) -> None:
    oracle = {"vlm_source": "oracle"}
    assert vlm_target_source(oracle, {"vlm": {"oracle": {"model": "oracle-scene-v1"}}}) == (
        "oracle-scene-v1 (oracle)"
    )
    assert vlm_target_source({"vlm_source": None}, {}) is None
    # a real VLM's annotation file: the model it holds for this recording
    path = tmp_path / "ann.jsonl"
    with AnnotationCache(path) as cache:
        cache.append(
            Annotation(
                recording_id="rec1",
                stamp_ns=1,
                prompt_version="v2",
                model="qwen2.5-vl-7b",
                source="openai",
                ok=True,
                scores=FrontierScores(0.1, 0.5, 0.2),
            )
        )
    cfg = {"vlm": {"annotations": str(path), "model": None, "prompt_version": None}}
    run = {"vlm_source": "cache", "recording_id": "rec1"}
    assert vlm_target_source(run, cfg) == "VLM qwen2.5-vl-7b (v2)"
    cfg["vlm"]["model"] = "gpt-4o"  # named in the config: that one
    assert vlm_target_source(run, cfg) == "VLM gpt-4o"
    missing = {"vlm": {"annotations": str(tmp_path / "gone.jsonl"), "model": None}}
    assert vlm_target_source(run, missing) == "VLM annotations gone.jsonl"


def test_a_run_without_config_reads_as_empty(tmp_path: Path) -> None:
    assert read_run_config(tmp_path) == {}
    (tmp_path / "config.yaml").write_text("vlm: {model: x}\n")
    assert read_run_config(tmp_path) == {"vlm": {"model": "x"}}
