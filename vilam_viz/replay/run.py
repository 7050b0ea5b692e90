"""One replay run end to end: (resolved config, recording) in, run directory out; the caller
gives the sinks (the CLI wires the viz stage's Rerun sink: `viz.replay_sinks`)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from vilam_viz.config import dump_config
from vilam_viz.errors import ReplayError
from vilam_viz.recording import open_recording
from vilam_viz.recording.frame import Frame
from vilam_viz.replay.config import TEACHER_MAP, VLM_MAP, ReplayConfig
from vilam_viz.replay.engine import ReplayEngine, require_frames, run_replay
from vilam_viz.replay.records import FrameResult, RunInfo, RunSummary
from vilam_viz.replay.results import RunRecorder
from vilam_viz.replay.sinks import ResultSink
from vilam_viz.replay.stack import MethodStack
from vilam_viz.replay.vlm_target import resolve_vlm_source

__all__ = ["CONFIG_NAME", "MakeSinks", "ReplayStart", "needed_maps", "replay_recording"]

# Builds a run's sinks once its directory exists: (run directory, config) -> sinks.
MakeSinks = Callable[[Path, ReplayConfig], Sequence[ResultSink]]

log = logging.getLogger(__name__)

CONFIG_NAME = "config.yaml"


@dataclass(frozen=True)
class ReplayStart:
    """Known once the recording is open and the models are loaded (for progress displays)."""

    info: RunInfo
    expected_frames: int | None


def needed_maps(cfg: ReplayConfig) -> list[str]:
    """Maps the run shows or compares: the camera panels', the variants' substitutes, the
    agreement pairs' (the methods add their own)."""
    keys = [k for k, _ in cfg.rerun.panels]
    for v in cfg.run_variants:
        keys += [c for s, c in cfg.variants[v].items() if s in keys]
    keys += [k for pair in cfg.agreement_pairs for k in pair]
    students = set(cfg.models.students)
    return sorted({k for k in keys if k in students or k == TEACHER_MAP})


def replay_recording(
    recording: Path,
    cfg: ReplayConfig,
    out_dir: Path,
    *,
    stack: MethodStack | None = None,
    make_sinks: MakeSinks | None = None,
    on_start: Callable[[ReplayStart], None] | None = None,
    on_frame: Callable[[FrameResult], None] | None = None,
    wrap_frames: Callable[[Iterable[Frame]], Iterator[Frame]] | None = None,
) -> RunSummary:
    """Replay `recording` into `out_dir` (config.yaml, metrics.json, frames.jsonl, keyframes/,
    world.json, plus what `make_sinks` writes: replay.rrd with `viz.replay_sinks`). Returns the
    run's summary; a Ctrl-C ends it early with status 'interrupted' and every file complete."""
    recording = Path(recording)
    if not recording.exists():
        raise ReplayError(f"{recording}: no such recording")
    out_dir = Path(out_dir)
    with open_recording(recording, cfg.recording) as rec:
        first, frames = require_frames(recording, rec.frames())
        out_dir.mkdir(parents=True, exist_ok=True)  # only once the recording reads
        dump_config(cfg, out_dir / CONFIG_NAME)
        has_gt = first.ground_truth is not None
        source = resolve_vlm_source(cfg.vlm, has_gt)
        notes: list[str] = []
        methods = cfg.computed_methods()
        if source == "none":
            dropped = [m for m in methods if cfg.methods.specs[m].map == VLM_MAP]
            methods = [m for m in methods if m not in dropped]
            if dropped:
                notes.append(
                    f"no VLM target (no annotations, no ground truth): {', '.join(dropped)} not run"
                )
        if stack is None:
            stack = MethodStack.from_config(
                cfg.models,
                cfg.vlm,
                cfg.methods,
                methods,
                extra_maps=needed_maps(cfg),
                vlm_source=source,
            )
        human = (
            "human: the recorded command, here the simulator's EXPERT driver standing in for a "
            "teleoperator (synthetic recording)"
            if has_gt
            else "human: the recorded teleoperation command"
        )
        scene = (
            "recording: SYNTHETIC (the project's simulator)"
            if has_gt
            else f"recording: {recording}"
        )
        info = RunInfo(
            name=cfg.name,
            recording=str(recording),
            recording_id=rec.info.recording_id,
            methods=stack.methods,
            maps=stack.map_keys,
            variants={v: cfg.variants[v] for v in cfg.run_variants},
            notes=[scene, human, *stack.notes, *notes],
            vlm_source=source,
            has_ground_truth=has_gt,
            config=cfg,
        )
        image_topic = rec.info.roles["image"].topic
        expected = rec.info.topics[image_topic].count if image_topic in rec.info.topics else None
        if on_start is not None:
            on_start(ReplayStart(info, expected))
        sinks = list(make_sinks(out_dir, cfg)) if make_sinks is not None else []
        engine = ReplayEngine(cfg, stack)
        recorder = RunRecorder(out_dir, cfg)
        stream: Iterable[Frame] = frames if wrap_frames is None else wrap_frames(frames)
        summary = run_replay(
            stream, engine, recorder, info, sinks, max_frames=cfg.max_frames, on_frame=on_frame
        )
    summary.paths.setdefault("config", str(out_dir / CONFIG_NAME))
    return summary
