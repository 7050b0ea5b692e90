"""Annotating recordings: frames on a time grid, the oracle or the VLM asked about each one not yet
cached, every answer appended."""

# Annotating recordings: pick frames on a time grid, ask the oracle or the VLM about each one not
# yet in the cache, and append every answer (or failure) to the JSONL cache.
#
# Resumable and idempotent: a key (recording_id, stamp_ns, prompt_version, model) with a successful
# line is never asked again, and one whose counted failures reached `openai.max_answer_attempts` is
# given up. Frames stream through a bounded window of in-flight requests, so memory stays flat
# however long the recording. With another executor (processes, Ray) each recording is a task: it
# sees what the cache held for it, and its lines come back to this process, the cache's one writer,
# which appends them once, in the recordings' order.

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.config import atomic_write_bytes
from vilam_viz.errors import VilamError, VlmError
from vilam_viz.executors import ExecutorSpec, WorkerDied, run_tasks
from vilam_viz.recording.frame import Frame
from vilam_viz.recording.inputs import InputLine
from vilam_viz.recording.reader import RecordingInfo
from vilam_viz.vlm.cache import TRANSPORT_KINDS, Annotation, AnnotationCache, AnnotationKey
from vilam_viz.vlm.client import ChatClient, RequestRejected, TransportFailure
from vilam_viz.vlm.config import VlmConfig, settings_id
from vilam_viz.vlm.frontiers import draw_frontiers, frontier_view
from vilam_viz.vlm.oracle import ORACLE_PROMPT_VERSION, oracle_scores
from vilam_viz.vlm.prompt import AnswerError, Prompt, build_messages, excerpt, parse_answer
from vilam_viz.vlm.scene_oracle import scene_terms

log = logging.getLogger(__name__)


class CacheView(Protocol):
    """What `annotate_frames` needs of a cache: the writer's `AnnotationCache` or a task's view."""

    path: Path

    def get(self, key: AnnotationKey) -> Annotation | None:
        """The successful annotation under `key`, if any."""

    def failures(self, key: AnnotationKey) -> int:
        """How many attempts under `key` failed."""

    def settings_for(self, model: str, prompt_version: str) -> set[str]:
        """The settings annotations of `model` and `prompt_version` were made with."""

    def append(self, rec: Annotation) -> None:
        """Add an annotation (or failure) record."""

    @property
    def n_ok(self) -> int:
        """How many successful annotations it holds."""


class Annotator(Protocol):
    """One source of frontier scores: the ground-truth oracle or a VLM endpoint."""

    source: str
    model: str
    prompt_version: str
    settings: str
    concurrency: int
    max_attempts: int
    abort_after: int

    def attempt(self, frame: Frame, recording_id: str, attempt: int) -> Annotation:
        """One try at a frame; per-frame failures come back as ok=False, fatal ones raise."""
        ...


def _record(a: Annotator, recording_id: str, frame: Frame, attempt: int, **kw: Any) -> Annotation:
    return Annotation(
        recording_id=recording_id,
        stamp_ns=frame.stamp_ns,
        prompt_version=a.prompt_version,
        model=a.model,
        source="oracle" if a.source == "oracle" else "openai",
        attempt=attempt,
        settings=a.settings,
        **kw,
    )


class OracleAnnotator:
    """Ground-truth oracle (a stand-in for the VLM; synthetic recordings only)."""

    source = "oracle"
    concurrency = 1  # microseconds per frame: threads would only add overhead
    max_attempts = 1
    abort_after = 1

    def __init__(self, cfg: VlmConfig) -> None:
        self.cfg = cfg
        self.model: str = cfg.oracle.model
        self.prompt_version = ORACLE_PROMPT_VERSION
        self.settings = settings_id(cfg.frontiers, cfg.oracle)

    def attempt(self, frame: Frame, recording_id: str, attempt: int) -> Annotation:
        """The oracle's annotation of `frame` (it needs the frame's ground truth)."""
        if frame.ground_truth is None:
            raise VlmError(
                f"recording {recording_id!r}: frame at {frame.stamp_ns} ns has no ground truth; "
                "the oracle works only on synthetic recordings (use --vlm openai for real ones)"
            )
        t0 = time.perf_counter()
        if self.cfg.oracle.model == "oracle-scene-v1":
            terms = scene_terms(
                frame.ground_truth, self.cfg.frontiers, self.cfg.oracle, frame.camera
            )
            scores, reasoning = terms.scores, terms.describe()
        else:
            scores = oracle_scores(frame.ground_truth, self.cfg.frontiers, self.cfg.oracle)
            reasoning = (
                f"ground-truth oracle (not a VLM): {_people(len(frame.ground_truth.people))}, "
                f"constant-velocity prediction over {self.cfg.frontiers.horizon_s:g} s"
            )
        return _record(
            self,
            recording_id,
            frame,
            attempt,
            ok=True,
            scores=scores,
            reasoning=reasoning,
            latency_s=time.perf_counter() - t0,
        )


def _people(n: int) -> str:
    return f"{n} person" if n == 1 else f"{n} people"


class OpenAIAnnotator:
    """A real VLM behind an OpenAI-compatible chat-completions endpoint."""

    source = "openai"

    def __init__(self, cfg: VlmConfig, client: ChatClient | None = None) -> None:
        self.cfg = cfg
        o = cfg.openai
        self.prompt = Prompt.load(o.prompt)
        self.model = o.model
        self.prompt_version = self.prompt.version
        self.settings = settings_id(cfg.frontiers, extra=self.prompt.sha)
        self.concurrency = o.concurrency
        self.max_attempts = o.max_answer_attempts
        self.abort_after = o.abort_after_failures
        self.client = client if client is not None else ChatClient(o)
        self._warned_camera = False

    def camera_for(self, frame: Frame, rgb: np.ndarray) -> CameraModel:
        """The frame's camera (recordings always set one), scaled to the image if it differs."""
        if frame.camera is None and not self._warned_camera:
            log.warning("frame without a camera model; using recording.camera from config")
            self._warned_camera = True
        return frame_camera(frame, rgb, self.cfg)

    def marked_jpeg(self, frame: Frame) -> bytes:
        """The image with the frontiers drawn, downscaled to `openai.image_width`, as JPEG."""
        return marked_jpeg(frame, self.cfg)

    def attempt(self, frame: Frame, recording_id: str, attempt: int) -> Annotation:
        """Ask the VLM about `frame`; the answer, or the failure, as a record."""

        def rec(**kw: Any) -> Annotation:
            # whatever the server sent is stored only as a bounded excerpt without secrets
            for k in ("error", "text"):
                if isinstance(kw.get(k), str):
                    kw[k] = self.client.redact(excerpt(kw[k]) or "")
            if isinstance(kw.get("reasoning"), str):
                kw["reasoning"] = self.client.redact(kw["reasoning"])
            return _record(self, recording_id, frame, attempt, **kw)

        try:
            jpeg = self.marked_jpeg(frame)
        except ValueError as err:  # an undecodable image in the recording: this frame fails
            return rec(ok=False, error_kind="bad_image", error=str(err))
        messages = build_messages(self.prompt, self.cfg.frontiers, jpeg, self.cfg.openai.detail)
        try:
            reply = self.client.complete(messages)
        except (TransportFailure, RequestRejected) as err:
            kind = "transport" if isinstance(err, TransportFailure) else "bad_request"
            return rec(
                ok=False,
                error_kind=kind,
                error=str(err),
                requests=err.requests,
                latency_s=err.latency_s,
            )
        timing = {"requests": reply.requests, "latency_s": reply.latency_s}
        if reply.refusal:
            return rec(
                ok=False,
                error_kind="refusal",
                error="the model refused",
                text=reply.refusal,
                **timing,
            )
        try:
            parsed = parse_answer(reply.content)
        except AnswerError as err:
            kind = "truncated" if reply.finish_reason == "length" else err.kind
            return rec(ok=False, error_kind=kind, error=str(err), text=reply.text, **timing)
        return rec(ok=True, scores=parsed.scores, reasoning=parsed.reasoning, **timing)


def frame_camera(frame: Frame, rgb: np.ndarray, cfg: VlmConfig) -> CameraModel:
    """The frame's camera (else `recording.camera`), scaled to the image if it differs."""
    h, w = rgb.shape[:2]
    cam = (
        frame.camera if frame.camera is not None else CameraModel.from_config(cfg.recording.camera)
    )
    return cam if (cam.width, cam.height) == (w, h) else cam.scaled(w, h)


def marked_jpeg(frame: Frame, cfg: VlmConfig) -> bytes:
    """What a VLM receives of `frame`: the frontiers drawn, downscaled to `openai.image_width`,
    JPEG at `openai.jpeg_quality` (the bytes `annotate --preview` writes)."""
    rgb = frame.image.rgb()
    marked = draw_frontiers(rgb, frame_camera(frame, rgb, cfg), cfg.frontiers)
    w_max = cfg.openai.image_width
    if marked.shape[1] > w_max:
        h = round(marked.shape[0] * w_max / marked.shape[1])
        marked = cv2.resize(marked, (w_max, h), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(
        ".jpg",
        cv2.cvtColor(marked, cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, cfg.openai.jpeg_quality],
    )
    if not ok:
        raise VlmError(f"cannot encode frame {frame.stamp_ns} as JPEG")
    return buf.tobytes()


# -- what a recording gives the annotation: the inputs statement and the frontier check ----------

CAMERA_ASSUMED_COST = (
    "intrinsics assumed: the frontier regions sit where this focal length and principal point "
    "put them"
)
MOUNT_ASSUMED_COST = (
    "the mount is not in the recording: the regions mark the ground {near:g}-{far:g} m ahead only "
    "for a camera mounted like this; on another robot they mark other ground and the VLM scores "
    "that; give the camera with --set recording.camera=FILE (fields as in "
    "configs/camera/realsense_d435i.yaml)"
)


def annotate_inputs(
    info: RecordingInfo, cfg: VlmConfig, camera_given: bool = False
) -> tuple[list[InputLine], str | None]:
    """The inputs statement of annotating a recording (the replay's lines for the image, the
    camera and ground truth, and a `frontiers` line: the mount they are drawn with and what they
    cover), and why the regions are (nearly) outside the image, or None."""
    lines: list[InputLine] = []
    for x in info.inputs:
        if x.role not in ("image", "camera", "ground_truth"):
            continue
        if x.role == "camera" and x.status == "assumed":
            if camera_given:
                x = InputLine("camera", "given", x.source, x.detail)
            else:
                x = InputLine("camera", "assumed", x.source, x.detail, (CAMERA_ASSUMED_COST,))
        lines.append(x)
    model = None if info.camera is None else info.camera.model
    if model is None:
        return lines, None
    f, c = cfg.frontiers, cfg.recording.camera
    view = frontier_view(model, f)
    problem = view.problem()
    if camera_given:  # the user's camera is not refused; the statement says what it shows
        costs = () if problem is None else (given_camera_warning(problem),)
    else:
        costs = (MOUNT_ASSUMED_COST.format(near=f.near, far=f.far),)
    mount = (
        f"{f.near:g}-{f.far:g} m ahead, for a camera {c.z:.2f} m high, pitched {c.pitch:.2f} rad "
        f"down, {c.x:.2f} m ahead of the robot origin"
    )
    lines.append(
        InputLine(
            "frontiers",
            "given" if camera_given else "assumed",
            "recording.camera",
            f"{mount}; the regions cover {view.text()}",
            costs,
        )
    )
    return lines, problem


def frontier_refusal(path: Path, problem: str) -> VlmError:
    """The one-line error for regions outside the image with a camera nobody gave."""
    return VlmError(
        f"{path}: the frontier regions fall outside the image with the assumed camera "
        f"({problem}); give the camera's mount and intrinsics with --set recording.camera=FILE "
        "(or frontiers.near/far), and see them first with --preview DIR"
    )


def given_camera_warning(problem: str) -> str:
    """The warning for regions outside the image with the camera the user gave (not refused)."""
    return (
        f"with the camera you gave, the frontier regions are (nearly) outside the image "
        f"({problem}): the VLM sees little of the ground it scores"
    )


def make_annotator(cfg: VlmConfig) -> Annotator:
    """The annotator `cfg.backend` names."""
    if cfg.backend == "oracle":
        return OracleAnnotator(cfg)
    return OpenAIAnnotator(cfg)


def select_frames(frames: Iterable[Frame], every_s: float) -> Iterator[Frame]:
    """The first frame in each `every_s` bin after the first frame's time (a drift-free grid)."""
    every_ns = max(1, round(every_s * 1e9))
    t0: int | None = None
    last_bin = -1
    for frame in frames:
        if t0 is None:
            t0 = frame.stamp_ns
        b = (frame.stamp_ns - t0) // every_ns
        if b > last_bin:
            last_bin = b
            yield frame


@dataclass
class AnnotateStats:
    """Counts for the progress bar and the final summary."""

    selected: int = 0  # frames on the time grid
    cached: int = 0  # already done in the cache (skipped)
    done: int = 0  # answered successfully in this run
    failed: int = 0  # given up in this run (attempt limit or transport)
    failed_attempts: int = 0  # failure lines written in this run
    requests: int = 0
    started: float = field(default_factory=time.perf_counter)
    expected: int | None = None  # estimated frames on the grid, when the recording says

    @property
    def elapsed_s(self) -> float:
        """Wall time since annotating started, s."""
        return time.perf_counter() - self.started

    @property
    def remaining(self) -> int | None:
        """Frames still to annotate (None: unknown)."""
        if self.expected is None:
            return None
        return max(0, self.expected - self.cached - self.done - self.failed)


ProgressFn = Callable[[AnnotateStats], None]


def check_settings(cache: CacheView, annotator: Annotator) -> None:
    """Refuse to mix annotations made with other frontier geometry, horizon, oracle or prompt."""
    other = cache.settings_for(annotator.model, annotator.prompt_version) - {annotator.settings}
    if other:
        raise VlmError(
            f"{cache.path}: holds {annotator.model}/{annotator.prompt_version} annotations made "
            f"with other settings ({', '.join(sorted(other))} vs {annotator.settings}: frontier "
            "geometry, horizon, oracle or prompt text changed); write them to another --out"
        )


def annotate_frames(
    frames: Iterable[Frame],
    recording_id: str,
    annotator: Annotator,
    cache: CacheView,
    every_s: float,
    stats: AnnotateStats | None = None,
    on_progress: ProgressFn | None = None,
) -> AnnotateStats:
    """Annotate the frames of one recording on the `every_s` grid that the cache lacks."""
    stats = stats or AnnotateStats()
    check_settings(cache, annotator)
    run = _FramesRun(recording_id, annotator, cache, stats, on_progress)
    todo = run.pending(frames, every_s)
    if annotator.concurrency <= 1:
        run.serially(todo)
    else:
        run.in_threads(todo)
    return stats


class _FramesRun:
    """One recording's annotation: the attempts per frame, the counts, and the breaker that
    stops after `abort_after` frames in a row could not reach the endpoint. The counters are
    touched only on the calling thread, so they need no lock."""

    def __init__(
        self,
        recording_id: str,
        annotator: Annotator,
        cache: CacheView,
        stats: AnnotateStats,
        on_progress: ProgressFn | None,
    ) -> None:
        self.recording_id = recording_id
        self.annotator = annotator
        self.cache = cache
        self.stats = stats
        self.on_progress = on_progress
        self.consecutive_transport = 0
        self.last_transport = ""

    def key_of(self, frame: Frame) -> AnnotationKey:
        """The frame's cache key (recording, stamp, prompt version, model)."""
        a = self.annotator
        return AnnotationKey(self.recording_id, frame.stamp_ns, a.prompt_version, a.model)

    def work(self, frame: Frame) -> list[Annotation]:
        """Up to the remaining attempts for one frame; each attempt's line is appended."""
        recs: list[Annotation] = []
        first = self.cache.failures(self.key_of(frame)) + 1
        for attempt in range(first, self.annotator.max_attempts + 1):
            rec = self.annotator.attempt(frame, self.recording_id, attempt)
            self.cache.append(rec)
            recs.append(rec)
            if rec.ok or rec.error_kind in TRANSPORT_KINDS:
                break
        return recs

    def settle(self, recs: list[Annotation]) -> None:
        """Count one frame's outcome (calling thread only)."""
        stats = self.stats
        stats.requests += sum(r.requests for r in recs)
        stats.failed_attempts += sum(not r.ok for r in recs)
        rec = recs[-1]
        if rec.ok:
            stats.done += 1
            self.consecutive_transport = 0
        else:
            stats.failed += 1
            if rec.error_kind in TRANSPORT_KINDS:
                self.consecutive_transport += 1
                self.last_transport = rec.error or ""
            else:
                self.consecutive_transport = 0
        if self.on_progress:
            self.on_progress(stats)

    def pending(self, frames: Iterable[Frame], every_s: float) -> Iterator[Frame]:
        """The frames on the `every_s` grid still to ask (not cached, attempts left)."""
        for frame in select_frames(frames, every_s):
            self.stats.selected += 1
            key = self.key_of(frame)
            if (
                self.cache.get(key) is not None
                or self.cache.failures(key) >= self.annotator.max_attempts
            ):
                self.stats.cached += 1
                if self.on_progress:
                    self.on_progress(self.stats)
                continue
            yield frame

    def breaker(self) -> None:
        """VlmError once `abort_after` frames in a row failed to reach the endpoint."""
        if self.consecutive_transport >= self.annotator.abort_after:
            raise VlmError(
                f"{self.consecutive_transport} frames in a row failed to reach the endpoint "
                f"(last: {self.last_transport}); {self.cache.n_ok} annotations are kept in "
                f"{self.cache.path}, run again to resume"
            )

    def serially(self, todo: Iterator[Frame]) -> None:
        """One frame at a time, checking the breaker after each."""
        for frame in todo:
            self.settle(self.work(frame))
            self.breaker()

    def in_threads(self, todo: Iterator[Frame]) -> None:
        """`concurrency` frames at once, at most twice that in flight; outcomes are counted
        here as they finish, and whatever is still queued is cancelled on the way out."""
        window = 2 * self.annotator.concurrency
        pool = ThreadPoolExecutor(self.annotator.concurrency, thread_name_prefix="vlm")
        in_flight: set[Future[list[Annotation]]] = set()
        try:
            for frame in todo:
                while len(in_flight) >= window:
                    finished, in_flight = _drain(in_flight, FIRST_COMPLETED)
                    for fut in finished:
                        self.settle(fut.result())
                    self.breaker()
                in_flight.add(pool.submit(self.work, frame))
            while in_flight:
                finished, in_flight = _drain(in_flight, FIRST_COMPLETED)
                for fut in finished:
                    self.settle(fut.result())
            self.breaker()
        finally:
            for fut in in_flight:
                fut.cancel()
            pool.shutdown(wait=True, cancel_futures=True)


def _drain(
    futs: set[Future[list[Annotation]]], how: str
) -> tuple[set[Future[list[Annotation]]], set[Future[list[Annotation]]]]:
    done, rest = wait(futs, return_when=how)
    return set(done), set(rest)


def expected_frames(duration_s: float, every_s: float) -> int:
    """About how many frames the grid picks from a recording this long (for the progress bar)."""
    return math.floor(max(duration_s, 0.0) / every_s + 1e-9) + 1


def annotate_recordings(
    paths: Sequence[Path],
    cfg: VlmConfig,
    out: Path,
    on_progress: ProgressFn | None = None,
    annotator: Annotator | None = None,
    executor: ExecutorSpec | None = None,
    *,
    camera_given: bool = False,
    on_inputs: Callable[[Path, list[InputLine]], None] | None = None,
    on_first_write: Callable[[], None] | None = None,
) -> AnnotateStats:
    """Annotate each recording into the cache at `out` with the configured backend; `executor`
    runs the recordings elsewhere (default: one after another in this process).

    Each recording's inputs statement goes to `on_inputs` first; one whose frontier regions fall
    (nearly) outside the image is refused unless `camera_given` (the user gave the camera).
    `on_first_write` runs before the first line is written (nothing is written by a run refused
    before it asks anything: no cache file, no config beside it)."""
    from vilam_viz.recording import open_recording

    annotator = annotator or make_annotator(cfg)
    recordings = [open_recording(Path(p), cfg.recording) for p in paths]
    try:
        if annotator.source == "oracle":
            for rec in recordings:
                if "ground_truth" not in rec.info.roles:
                    raise VlmError(
                        f"{rec.info.path}: no ground-truth topic; the oracle (a stand-in for the "
                        "VLM) works only on synthetic recordings, use --vlm openai for real ones"
                    )
        for rec in recordings:
            lines, problem = annotate_inputs(rec.info, cfg, camera_given)
            if on_inputs is not None:
                on_inputs(rec.info.path, lines)
            if problem is not None and not camera_given:
                raise frontier_refusal(rec.info.path, problem)
        stats = AnnotateStats(
            expected=sum(expected_frames(r.info.duration_s, cfg.every_s) for r in recordings)
        )
        with AnnotationCache(out, on_first_append=on_first_write) as cache:
            check_settings(cache, annotator)
            if executor is not None and executor.kind != "local" and len(recordings) > 1:
                ids = [r.info.recording_id for r in recordings]  # (workers open them again)
                _annotate_tasks(paths, ids, cfg, cache, annotator, stats, on_progress, executor)
                return stats
            for rec in recordings:
                annotate_frames(
                    rec.frames(),
                    rec.info.recording_id,
                    annotator,
                    cache,
                    cfg.every_s,
                    stats,
                    on_progress,
                )
    finally:
        for rec in recordings:
            rec.close()
    return stats


def preview_recordings(
    paths: Sequence[Path],
    cfg: VlmConfig,
    out_dir: Path,
    *,
    camera_given: bool = False,
    on_inputs: Callable[[Path, list[InputLine]], None] | None = None,
) -> tuple[list[Path], list[str]]:
    """Write the marked image a VLM would receive for each frame on the `every_s` grid to
    `out_dir` (RECORDING-STAMP_NS.jpg, the bytes `marked_jpeg` sends); asks nothing and writes no
    cache. Returns the files and a note per recording whose regions annotating would refuse."""
    from vilam_viz.recording import open_recording

    written: list[Path] = []
    notes: list[str] = []
    out_dir = Path(out_dir)
    for p in paths:
        with open_recording(Path(p), cfg.recording) as rec:
            lines, problem = annotate_inputs(rec.info, cfg, camera_given)
            if on_inputs is not None:
                on_inputs(rec.info.path, lines)
            if problem is not None and not camera_given:
                notes.append(f"annotating would be refused: {frontier_refusal(Path(p), problem)}")
            stem = Path(p).name.split(".")[0]
            for frame in select_frames(rec.frames(), cfg.every_s):
                try:
                    data = marked_jpeg(frame, cfg)
                except ValueError as err:  # an undecodable image: annotating fails it too
                    notes.append(f"{p}: frame at {frame.stamp_ns} ns not written ({err})")
                    continue
                out_dir.mkdir(parents=True, exist_ok=True)
                target = out_dir / f"{stem}-{frame.stamp_ns}.jpg"
                atomic_write_bytes(target, data)
                written.append(target)
    return written, notes


# -- one recording as a task (processes, Ray) ----------------------------------------------------


class TaskCache:
    """One task's view of the cache: what the writer's cache held for its recording, and the
    lines this task made (kept here; the writer appends them when the task returns)."""

    def __init__(
        self,
        path: Path,
        ok: dict[AnnotationKey, Annotation],
        failures: dict[AnnotationKey, int],
        settings: set[str],
        model: str,
        prompt_version: str,
    ) -> None:
        self.path = Path(path)
        self._ok = dict(ok)
        self._failures = dict(failures)
        self._settings = {(model, prompt_version): set(settings)}
        self.records: list[Annotation] = []

    def get(self, key: AnnotationKey) -> Annotation | None:
        """The successful annotation under `key`, if any."""
        return self._ok.get(key)

    def failures(self, key: AnnotationKey) -> int:
        """How many attempts under `key` failed."""
        return self._failures.get(key, 0)

    def settings_for(self, model: str, prompt_version: str) -> set[str]:
        """The settings annotations of `model` and `prompt_version` were made with."""
        return set(self._settings.get((model, prompt_version), set()))

    def append(self, rec: Annotation) -> None:
        """Add an annotation (or failure) record."""
        self.records.append(rec)
        self._settings.setdefault((rec.model, rec.prompt_version), set()).add(rec.settings)
        if rec.ok:
            self._ok.setdefault(rec.key, rec)
        elif rec.error_kind not in TRANSPORT_KINDS:
            self._failures[rec.key] = self._failures.get(rec.key, 0) + 1

    @property
    def n_ok(self) -> int:
        """How many successful annotations it holds."""
        return len(self._ok)


@dataclass
class TaskResult:
    """What annotating one recording elsewhere gave: its lines, counts, and the error (a
    `VilamError`'s message) that stopped it, if one did."""

    records: list[Annotation]
    stats: AnnotateStats
    error: str | None = None


_ANNOTATORS: dict[str, Annotator] = {}


def _worker_annotator(cfg: VlmConfig) -> Annotator:
    """The annotator of `cfg`, built once per worker process (a VLM client, its prompt)."""
    key = cfg.model_dump_json()
    if key not in _ANNOTATORS:
        _ANNOTATORS[key] = make_annotator(cfg)
    return _ANNOTATORS[key]


def annotate_recording_task(path: str, cfg: VlmConfig, view: TaskCache) -> TaskResult:
    """Annotate one recording into `view` (runs in a worker; the recording is opened there)."""
    from vilam_viz.recording import open_recording

    stats = AnnotateStats()
    try:
        annotator = _worker_annotator(cfg)
        with open_recording(Path(path), cfg.recording) as rec:
            annotate_frames(
                rec.frames(), rec.info.recording_id, annotator, view, cfg.every_s, stats
            )
    except VilamError as err:  # the lines made before it are kept
        return TaskResult(view.records, stats, str(err))
    return TaskResult(view.records, stats)


_COUNTS = ("selected", "cached", "done", "failed", "failed_attempts", "requests")


def _annotate_tasks(
    paths: Sequence[Path],
    ids: list[str],
    cfg: VlmConfig,
    cache: AnnotationCache,
    annotator: Annotator,
    stats: AnnotateStats,
    on_progress: ProgressFn | None,
    executor: ExecutorSpec,
) -> None:
    settings = cache.settings_for(annotator.model, annotator.prompt_version)
    calls = []
    for p, rid in zip(paths, ids, strict=True):
        ok, failed = cache.entries(rid)
        view = TaskCache(
            cache.path, ok, failed, settings, annotator.model, annotator.prompt_version
        )
        calls.append((str(p), cfg, view))
    done: dict[int, TaskResult | None] = {}
    next_i = 0
    errors: list[str] = []
    died: list[str] = []

    def commit(i: int) -> None:
        res = done.pop(i)
        if res is None:
            return
        for rec in res.records:  # the one writer: each line once
            cache.append(rec)
        for k in _COUNTS:
            setattr(stats, k, getattr(stats, k) + getattr(res.stats, k))
        if res.error is not None:
            errors.append(f"{paths[i]}: {res.error}")
        if on_progress is not None:
            on_progress(stats)

    try:
        for i, res in run_tasks(executor, annotate_recording_task, calls):
            if isinstance(res, WorkerDied):
                died.append(str(paths[i]))
                log.error("%s: the worker annotating it died (%s)", paths[i], res)
                res = None
            done[i] = res
            while next_i in done:  # lines in the recordings' order, as the local run writes
                commit(next_i)
                next_i += 1
            if errors:
                break
    finally:  # work that finished is kept, in order, whatever stopped the run
        for i in sorted(done):
            commit(i)
    if errors:
        raise VlmError(errors[0])
    if died:
        raise VlmError(
            f"{', '.join(died)}: the worker annotating it died; the other recordings' "
            f"annotations are kept in {cache.path}, run again to resume"
        )
