"""One replay run end to end: (resolved config, recording) in, run directory out; the caller
gives the sinks (the CLI wires the viz stage's Rerun sink: `viz.replay_sinks`)."""

from __future__ import annotations

import contextlib
import json
import logging
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from vilam_viz.config import atomic_write_text
from vilam_viz.core.calibration import recording_calibration
from vilam_viz.core.config import TEACHER_MAP, VLM_MAP
from vilam_viz.core.records import FrameResult, RunInfo, RunSummary
from vilam_viz.core.sinks import ProcessSink, ResultSink
from vilam_viz.core.stack import MethodStack
from vilam_viz.core.vlm_target import VlmSource, resolve_vlm_source
from vilam_viz.errors import ReplayError, VilamError
from vilam_viz.planning import RolloutCache
from vilam_viz.recording import Recording, open_recording
from vilam_viz.recording.frame import Frame
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.engine import ReplayEngine, require_frames, run_replay
from vilam_viz.replay.inputs import config_header, human_note, run_inputs
from vilam_viz.replay.perceiver import PerceptionProcess, StackOutline
from vilam_viz.replay.results import RunRecorder
from vilam_viz.replay.staging import StagedRun
from vilam_viz.rundirs import CONFIG_NAME, FAILED_NAME, METRICS_NAME, write_config

__all__ = [
    "CONFIG_NAME",
    "MakeSinks",
    "ReplayStart",
    "build_stack",
    "check_annotations",
    "named_students",
    "needed_maps",
    "perception_in_child",
    "planning_stack",
    "replay_recording",
    "run_methods",
    "sink_in_child",
    "usable_cores",
]

# Builds a run's sinks once its directory exists: (run directory, config) -> sinks.
MakeSinks = Callable[[Path, ReplayConfig], Sequence[ResultSink]]

log = logging.getLogger(__name__)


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


def run_methods(
    cfg: ReplayConfig, has_ground_truth: bool
) -> tuple[VlmSource, list[str], list[str]]:
    """(VLM source, computed methods, methods dropped): without a VLM target (no annotations,
    no ground truth) the methods that plan on it are not run."""
    source = resolve_vlm_source(cfg.vlm, has_ground_truth)
    methods = cfg.computed_methods()
    dropped = []
    if source == "none":
        dropped = [m for m in methods if cfg.methods.specs[m].map == VLM_MAP]
        methods = [m for m in methods if m not in dropped]
    return source, methods, dropped


def named_students(cfg: ReplayConfig) -> list[str]:
    """The students a replay of `cfg` loads: those of its methods and of the maps it shows."""
    keys = {cfg.methods.specs[m].map for m in cfg.computed_methods()} | set(needed_maps(cfg))
    return sorted(k for k in keys if k in cfg.models.students)


def check_annotations(stack: MethodStack, cfg: ReplayConfig, recording_id: str) -> None:
    """A ReplayError when the annotation file the run names holds nothing for this recording
    (made for another one, or of another model or prompt than `vlm.model`/`vlm.prompt_version`)."""
    store = None if stack.vlm is None else stack.vlm.store
    if store is None or store.annotations(recording_id, cfg.vlm.model, cfg.vlm.prompt_version):
        return
    held = store.sources(recording_id)
    what = (
        f"only {', '.join(f'{m}/{p}' for m, p in held)} (not vlm.model={cfg.vlm.model}, "
        f"vlm.prompt_version={cfg.vlm.prompt_version})"
        if held
        else f"no annotation of this recording (id {recording_id})"
    )
    raise ReplayError(
        f"{cfg.vlm.annotations}: {what}; annotate it with `vilam-viz annotate RECORDING --out "
        "FILE`, or give the annotation file of this recording"
    )


def sink_in_child(cfg: ReplayConfig, make_sinks: MakeSinks, expected: int | None) -> bool:
    """Whether a replay of `cfg` logs in a child process (`pipeline.sink_process`): true, or
    auto with at least `sink_process_frames` frames to replay (`expected`, the recording's
    image count, capped by `max_frames`) and two or more usable cores; only with Rerun on and
    `make_sinks` picklable."""
    mode = cfg.pipeline.sink_process
    if not mode or not cfg.rerun.enabled or not ProcessSink.usable(make_sinks):
        return False
    return _child_wanted(mode, cfg, expected, cfg.pipeline.sink_process_frames)


def perception_in_child(cfg: ReplayConfig, expected: int | None, own_stack: bool) -> bool:
    """Whether a replay of `cfg` perceives in a child process (`pipeline.perception_process`):
    only with prefetch and a stack the replay builds itself (`own_stack`); true, or auto with at
    least `perception_process_frames` frames to replay and two or more usable cores."""
    mode = cfg.pipeline.perception_process
    if not mode or not cfg.pipeline.prefetch or not own_stack:
        return False
    return _child_wanted(mode, cfg, expected, cfg.pipeline.perception_process_frames)


def _child_wanted(
    mode: bool | str, cfg: ReplayConfig, expected: int | None, from_frames: int
) -> bool:
    """A child process's `mode` (true, or auto) decided: auto wants at least `from_frames`
    frames to replay (`expected`, capped by `max_frames`) and two or more usable cores."""
    if mode != "auto":
        return True
    if expected is None:
        return False
    frames = expected if cfg.max_frames is None else min(expected, cfg.max_frames)
    return frames >= from_frames and usable_cores() >= 2


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity where the OS tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def build_stack(
    cfg: ReplayConfig,
    source: VlmSource,
    methods: Sequence[str],
    recording: Path | Sequence[Path] | None = None,
) -> MethodStack:
    """The maps and planners of a replay computing `methods` with VLM source `source`; the
    planners share one `RolloutCache` (a frame's methods plan from one velocity and scan).
    An int8 stream (precision int8 or auto) calibrates on the first frames of `recording`
    (`core.calibration`; None: the shipped sample recording's)."""
    calibration = None if recording is None else recording_calibration(recording, cfg.recording)
    return MethodStack.from_config(
        cfg.models,
        cfg.vlm,
        cfg.methods,
        list(methods),
        extra_maps=needed_maps(cfg),
        vlm_source=source,
        plan_cache=RolloutCache(),
        calibration=calibration,
    )


def planning_stack(cfg: ReplayConfig, source: VlmSource, outline: StackOutline) -> MethodStack:
    """The planners and VLM target of a replay whose models run in a `PerceptionProcess`
    (nothing loaded here): the methods, map kinds and notes of the child's stack."""
    stack = MethodStack.from_config(
        cfg.models,
        cfg.vlm,
        cfg.methods,
        outline.methods,
        vlm_source=source,
        plan_cache=RolloutCache(),
        map_kinds=outline.map_kinds,
    )
    stack.notes = list(outline.notes)
    return stack


def replay_recording(
    recording: Path | Sequence[Path],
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
    run's summary; a Ctrl-C ends it early with status 'interrupted' and every file complete.

    The run is staged beside `out_dir` and moved in when it ends (`staging.StagedRun`): a
    failure before the first frame leaves nothing, a later one only `<out_dir>.failed/`
    (config.yaml, replay.incomplete.rrd, FAILED.txt); `out_dir` never mixes two runs."""
    first_path, parts = _recording_parts(recording)
    staged = StagedRun(Path(out_dir))
    with open_recording(parts, cfg.recording) as rec:
        first, frames = require_frames(first_path, rec.frames())
        out_dir = staged.open()  # only once the recording reads
        done = 0

        def counted(r: FrameResult) -> None:
            nonlocal done
            done += 1
            if on_frame is not None:
                on_frame(r)

        try:
            write_config(cfg, out_dir)
            expected = _image_count(rec)
            chosen = run_methods(cfg, first.ground_truth is not None)
            own = stack is None and wrap_frames is None  # (a caller's stack: the thread)
            with (
                _sink_child(make_sinks, out_dir, cfg, expected) as child,
                _perception_child(parts, cfg, chosen, expected, own) as perceiver,
            ):
                summary = _replay_into(
                    first_path,
                    parts,
                    rec,
                    cfg,
                    out_dir,
                    first,
                    frames,
                    chosen,
                    stack,
                    make_sinks,
                    child,
                    perceiver,
                    expected,
                    on_start,
                    counted,
                    wrap_frames,
                )
            summary.paths.setdefault("config", str(out_dir / CONFIG_NAME))
            for k, v in list(summary.paths.items()):
                summary.paths[k] = staged.path_in_out(v)
            _rewrite_files(out_dir / METRICS_NAME, summary.paths)
        except BaseException as err:
            kept = staged.fail(err, done, first_path)
            if kept is not None and isinstance(err, VilamError):
                note = (
                    f"; the {done} frames before it are kept in {kept}/ (see {FAILED_NAME}), "
                    f"{staged.out} is unchanged"
                )
                try:
                    wrapped = type(err)(f"{err}{note}")
                except TypeError:  # an error type with another signature: say it as it is
                    raise err from None
                raise wrapped from err
            raise
    staged.commit()
    return summary


def _recording_parts(recording: Path | Sequence[Path]) -> tuple[Path, Path | list[Path]]:
    """(the path that names the run, what is read: it, or the parts of a split recording read
    as one); a ReplayError for a part that does not exist."""
    paths = [Path(recording)] if isinstance(recording, str | Path) else [Path(p) for p in recording]
    for p in paths:
        if not p.exists():
            raise ReplayError(f"{p}: no such recording")
    return paths[0], paths if len(paths) > 1 else paths[0]


def _rewrite_files(metrics: Path, paths: dict[str, str]) -> None:
    """metrics.json's `files` as they are once the run is moved into its folder."""
    if metrics.is_file():
        doc = json.loads(metrics.read_text(encoding="utf-8"))
        doc["files"] = dict(paths)
        atomic_write_text(metrics, json.dumps(doc, indent=1, allow_nan=False))


def _image_count(rec: Recording) -> int | None:
    """How many camera images the recording's index lists (None: it does not say)."""
    topic = rec.info.roles["image"].topic
    return rec.info.topics[topic].count if topic in rec.info.topics else None


@contextlib.contextmanager
def _sink_child(
    make_sinks: MakeSinks | None, out_dir: Path, cfg: ReplayConfig, expected: int | None
) -> Iterator[ProcessSink | None]:
    """The sink's child process where the run logs in one (`sink_in_child`), started now, so its
    start-up overlaps the models' loading; ended if the run fails before its sinks open."""
    child = (
        ProcessSink(make_sinks, out_dir, cfg)
        if make_sinks is not None and sink_in_child(cfg, make_sinks, expected)
        else None
    )
    try:
        yield child
    except BaseException:
        if child is not None:
            child.cancel()  # (a child whose sinks opened is closed by `run_replay` itself)
        raise


@contextlib.contextmanager
def _perception_child(
    parts: Path | Sequence[Path],
    cfg: ReplayConfig,
    chosen: tuple[VlmSource, list[str], list[str]],
    expected: int | None,
    own_stack: bool,
) -> Iterator[PerceptionProcess | None]:
    """The perception's child process where the run perceives in one (`perception_in_child`),
    started now, so its model loading overlaps the run's start-up; ended when the run ends."""
    if not perception_in_child(cfg, expected, own_stack):
        yield None
        return
    source, methods, _ = chosen
    perceiver = PerceptionProcess(parts, cfg, source, methods, build_stack)
    try:
        yield perceiver
    finally:
        perceiver.close()


def _own_stack(
    cfg: ReplayConfig,
    source: VlmSource,
    methods: Sequence[str],
    parts: Path | Sequence[Path],
    perceiver: PerceptionProcess | None,
) -> MethodStack:
    """The run's stack: built here (`build_stack`), or its planners only once the perception's
    child has built the models (`planning_stack`)."""
    if perceiver is None:
        return build_stack(cfg, source, methods, parts)
    from vilam_viz.metrics.frechet import warm_compiled

    warm_compiled()  # (numba's import and first call, while the child loads the models)
    return planning_stack(cfg, source, perceiver.outline())


def _replay_into(
    recording: Path,
    parts: Path | Sequence[Path],
    rec: Recording,
    cfg: ReplayConfig,
    out_dir: Path,
    first: Frame,
    frames: Iterator[Frame],
    chosen: tuple[VlmSource, list[str], list[str]],
    stack: MethodStack | None,
    make_sinks: MakeSinks | None,
    child: ProcessSink | None,
    perceiver: PerceptionProcess | None,
    expected: int | None,
    on_start: Callable[[ReplayStart], None] | None,
    on_frame: Callable[[FrameResult], None],
    wrap_frames: Callable[[Iterable[Frame]], Iterator[Frame]] | None,
) -> RunSummary:
    """The run itself, written into `out_dir` (the staging folder): the models, the run's
    statement and the frames. `recording` names the run, `parts` is what was read (the parts of
    a split recording); `chosen`: `run_methods`' answer; `child`: the sink process, started (`_sink_child`); `perceiver`: the
    perception's process, started (`_perception_child`), which loads the models instead."""
    has_gt = first.ground_truth is not None
    source, methods, dropped = chosen
    notes: list[str] = []
    if dropped:
        notes.append(
            f"no VLM target (no annotations, no ground truth): {', '.join(dropped)} not run"
        )
    if stack is None:
        stack = _own_stack(cfg, source, methods, parts, perceiver)
    check_annotations(stack, cfg, rec.info.recording_id)
    # the inputs statement: what the recording had, what was derived, what cannot be computed
    final = rec.final_pose() if cfg.goal.source == "final" else None
    final_pose = None if final is None else final[1]
    inputs = run_inputs(rec.info, cfg, stack.methods, final_pose)
    human = human_note(inputs, has_gt)
    atomic_write_text(
        out_dir / CONFIG_NAME,
        config_header(inputs) + (out_dir / CONFIG_NAME).read_text(encoding="utf-8"),
    )
    scene = (
        "recording: SYNTHETIC (the project's simulator)" if has_gt else f"recording: {recording}"
    )
    info = RunInfo(
        name=cfg.name,
        recording=str(recording),
        recording_id=rec.info.recording_id,
        methods=stack.methods,
        maps=stack.map_keys,
        variants={v: cfg.variants[v] for v in cfg.run_variants},
        notes=[scene, human, *stack.notes, *notes, *(f"inputs: {x.text()}" for x in inputs)],
        vlm_source=source,
        has_ground_truth=has_gt,
        config=cfg,
        inputs=[x.to_dict() for x in inputs],
    )
    if on_start is not None:
        on_start(ReplayStart(info, expected))
    sinks: list[ResultSink] = []
    if child is not None:
        sinks = [child]  # logging on its own core
    elif make_sinks is not None:
        sinks = list(make_sinks(out_dir, cfg))
    # a long replay (its perception in a child) pays numba's first call once: the chosen
    # rollouts' Fréchet through the compiled DP where it is installed (the same bits)
    engine = ReplayEngine(cfg, stack, final_pose=final_pose, compiled_frechet=perceiver is not None)
    recorder = RunRecorder(out_dir, cfg)
    stream: Iterable[Frame] = frames if wrap_frames is None else wrap_frames(frames)
    return run_replay(
        stream,
        engine,
        recorder,
        info,
        sinks,
        max_frames=cfg.max_frames,
        on_frame=on_frame,
        perceived=None if perceiver is None else perceiver.frames(),
    )
