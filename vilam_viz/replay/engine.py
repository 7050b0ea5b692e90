"""The open-loop driver: a recording's Frame stream through `step.step_frame` into the sinks, with
flat memory (it looks ahead only as far as the human's future path needs: `Lookahead`)."""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import logging
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vilam_viz.core.observation import Observation, recorded_goal
from vilam_viz.core.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.core.sinks import ResultSink
from vilam_viz.core.stack import MethodStack, Perception
from vilam_viz.core.step import StepSettings, probe_labels, step_frame
from vilam_viz.errors import ReplayError
from vilam_viz.metrics import human_future_path
from vilam_viz.metrics.probe import ProbeLabels
from vilam_viz.planning import goal_in_robot_frame
from vilam_viz.recording.frame import Frame
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.results import RunRecorder
from vilam_viz.types import Pose2D

__all__ = [
    "InFlightFrame",
    "Lookahead",
    "ReplayEngine",
    "agreement_pairs",
    "require_frames",
    "run_replay",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameWindow:
    """A frame and the recorded poses from it up to the look-ahead horizon."""

    frame: Frame
    stamps_ns: np.ndarray  # (K,) strictly increasing, the frame's own first when it has a pose
    poses: np.ndarray  # (K, 3)


class Lookahead:
    """Yields each frame with the poses of the frames up to `horizon_ns` after it."""

    # Holds only those frames (their recorded bytes; images are decoded later, one at a time), so
    # memory is bounded by the horizon, not the recording.

    def __init__(self, frames: Iterable[Frame], horizon_ns: int) -> None:
        self._it = iter(frames)
        self.horizon_ns = int(horizon_ns)
        self._buf: deque[Frame] = deque()
        self._done = False

    def _fill(self) -> None:
        while not self._done and (
            not self._buf or self._buf[-1].stamp_ns - self._buf[0].stamp_ns < self.horizon_ns
        ):
            try:
                self._buf.append(next(self._it))
            except StopIteration:
                self._done = True

    def __iter__(self) -> Iterator[FrameWindow]:
        while True:
            self._fill()
            if not self._buf:
                return
            frame = self._buf[0]
            stamps, poses, last = [], [], None
            for f in self._buf:
                if f.pose is not None and (last is None or f.stamp_ns > last):
                    stamps.append(f.stamp_ns)
                    poses.append(tuple(f.pose))
                    last = f.stamp_ns
            self._buf.popleft()
            yield FrameWindow(
                frame,
                np.asarray(stamps, dtype=np.int64),
                np.asarray(poses, dtype=np.float64).reshape(-1, 3),
            )


def agreement_pairs(cfg: ReplayConfig, maps: Sequence[str]) -> list[tuple[str, str]]:
    """The configured pairs, plus the same pairs for each variant's substituted student, kept
    where both maps exist."""
    pairs = list(cfg.agreement_pairs)
    for v in cfg.run_variants:
        subs = cfg.variants[v]
        for a, b in cfg.agreement_pairs:
            p = (subs.get(a, a), subs.get(b, b))
            if p not in pairs:
                pairs.append(p)
    return [(a, b) for a, b in pairs if a in maps and b in maps]


class ReplayEngine:
    """Turns a Frame stream into FrameResults: goal, maps, plans and per-frame metrics."""

    def __init__(
        self,
        cfg: ReplayConfig,
        stack: MethodStack,
        final_pose: Pose2D | None = None,
        *,
        compiled_frechet: bool = False,
    ) -> None:
        self.cfg = cfg
        self.stack = stack
        self.final_pose = final_pose  # where the recording's odometry ends (goal.source final)
        self.pairs = agreement_pairs(cfg, stack.map_keys)
        horizon = max((p.config.horizon_s for p, _ in stack.planners.values()), default=0.0)
        if cfg.goal.source != "recorded":
            horizon = max(horizon, cfg.goal.future_s)
        horizon = max(horizon, cfg.rerun.human_future_s)
        step_s = min((p.config.step_s for p, _ in stack.planners.values()), default=0.1)
        n = max(2, round(cfg.rerun.human_future_s / step_s))
        self.display_times = np.linspace(cfg.rerun.human_future_s / n, cfg.rerun.human_future_s, n)
        self.horizon_ns = round(horizon * 1e9)
        self.settings = StepSettings.for_stack(
            stack,
            self.pairs,
            min_target_mass=cfg.bookmarks.min_target_mass,
            display_times=self.display_times,
            probe=True,
            compiled_frechet=compiled_frechet,
        )
        self._t0: int | None = None
        self._warned_goal = False

    def _goal(self, ahead: FrameWindow) -> tuple[np.ndarray, str]:
        frame, g = ahead.frame, self.cfg.goal
        if g.source == "final" and self.final_pose is not None and frame.pose is not None:
            f = self.final_pose
            return goal_in_robot_frame((f.x, f.y), frame.pose), "final"
        if g.source in ("auto", "recorded"):
            rec = recorded_goal(frame)
            if rec is not None:
                return rec, "recorded"
            if g.source == "recorded" and not self._warned_goal:
                log.warning(
                    "frame %d: no recorded goal (or pose); steering straight ahead", frame.index
                )
                self._warned_goal = True
        if g.source != "recorded" and frame.pose is not None and len(ahead.stamps_ns):
            fut = human_future_path(
                ahead.stamps_ns, ahead.poses, frame.stamp_ns, np.array([g.future_s])
            )
            if len(fut) == 0:  # the recording ends sooner: where it ends
                fut = human_future_path(
                    ahead.stamps_ns,
                    ahead.poses,
                    frame.stamp_ns,
                    np.array([(ahead.stamps_ns[-1] - frame.stamp_ns) * 1e-9]),
                )
            if len(fut) and np.hypot(*fut[-1]) > 1e-3:
                return fut[-1], "future"
        return np.array([g.fallback_distance, 0.0]), "ahead"

    def observe(self, ahead: FrameWindow) -> InFlightFrame:
        """Decode the frame's image, find its goal, and build the stack's observation."""
        frame = ahead.frame
        if self._t0 is None:
            self._t0 = frame.stamp_ns
        t0 = time.perf_counter()
        rgb = frame.image.rgb()  # decoded once; the stack and the sinks reuse it
        t_decode = (time.perf_counter() - t0) * 1e3
        goal, goal_source = self._goal(ahead)
        obs = Observation.from_frame(
            frame, goal, rgb, fallback_distance=self.cfg.goal.fallback_distance
        )
        return InFlightFrame(ahead, obs, goal_source, {"decode": t_decode})

    def perceive(self, batch: Sequence[InFlightFrame]) -> list[InFlightFrame]:
        """`batch` with its maps and VLM targets (one batched backbone pass) and probe labels."""
        seen = self.stack.perceive_many([p.obs for p in batch])
        out = []
        for p, s in zip(batch, seen, strict=True):
            t0 = time.perf_counter()
            labels = probe_labels(p.window.frame, p.obs, self.settings, s.map_size.hw)
            lat = {**p.latency_ms, "labels": (time.perf_counter() - t0) * 1e3}
            out.append(dataclasses.replace(p, perception=s, labels=labels, latency_ms=lat))
        return out

    def finish(self, p: InFlightFrame) -> FrameResult:
        """The frame's record from its observation (perceived or not): plans, metrics."""
        frame, ahead = p.window.frame, p.window
        assert self._t0 is not None
        have_future = frame.pose is not None and len(ahead.stamps_ns) > 0

        def future(times: np.ndarray) -> np.ndarray:
            if not have_future:
                return np.zeros((0, 2))
            return human_future_path(ahead.stamps_ns, ahead.poses, frame.stamp_ns, times)

        return step_frame(
            self.stack,
            p.obs,
            frame,
            self.settings,
            time_s=(frame.stamp_ns - self._t0) * 1e-9,
            goal_source=p.goal_source,
            human=frame.command,
            future=future,
            latency_ms=p.latency_ms,
            perception=p.perception,
            labels=p.labels,
        )

    def process(self, ahead: FrameWindow) -> FrameResult:
        """One frame: decode, goal, then the shared step (maps, plans, metrics vs the human)."""
        return self.finish(self.observe(ahead))

    def results(
        self,
        frames: Iterable[Frame],
        limit: int | None = None,
        perceived: Iterable[InFlightFrame] | None = None,
    ) -> Generator[FrameResult, None, None]:
        """Each frame's record, in order (looking ahead as far as `horizon_ns`; at most `limit`).

        With `pipeline.prefetch` a thread decodes and perceives the frames ahead of the one being
        planned (`pipeline.batch_frames` at a time); close the iterator to stop it. `perceived`:
        the frames observed and perceived elsewhere (a `perceiver.PerceptionProcess`, which
        applies the limit), planned here in their order; `frames` is then not read."""
        if perceived is not None:
            for p in perceived:
                if self._t0 is None:
                    self._t0 = p.window.frame.stamp_ns
                yield self.finish(p)
            return
        windows = Lookahead(frames, self.horizon_ns)
        if not self.cfg.pipeline.prefetch:
            for n, ahead in enumerate(windows, start=1):
                yield self.process(ahead)
                if limit is not None and n >= limit:
                    return
            return
        with _Prefetch(self, windows, self.cfg.pipeline.batch_frames, limit) as ready:
            for p in ready:
                yield self.finish(p)


@dataclass(frozen=True)
class InFlightFrame:
    """A frame on its way through the engine: its observation, then (ahead) its perception."""

    window: FrameWindow
    obs: Observation
    goal_source: str
    latency_ms: dict[str, float]
    perception: Perception | None = None
    labels: ProbeLabels | None = None


class _Failed:
    def __init__(self, err: BaseException) -> None:
        self.err = err


_END = object()


class _Prefetch:
    """A thread that observes and perceives frames `batch` at a time into a bounded queue."""

    # Torch, OpenCV and numpy release the GIL in their kernels, so the backbone pass and the JPEG
    # decode run beside the planners of earlier frames. The queue holds at most two batches, so
    # memory stays bounded; a failure is handed over in order, after the frames before it.

    def __init__(
        self, engine: ReplayEngine, windows: Iterable[FrameWindow], batch: int, limit: int | None
    ) -> None:
        self.engine, self.windows = engine, windows
        self.batch, self.limit = max(1, batch), limit
        self.queue: queue.Queue[object] = queue.Queue(maxsize=2 * self.batch)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="replay-prefetch", daemon=True)

    def __enter__(self) -> Iterator[InFlightFrame]:
        self.thread.start()
        return self._items()

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        while self.thread.is_alive():
            with contextlib.suppress(queue.Empty):  # unblock a producer on a full queue
                self.queue.get(timeout=0.05)
        self.thread.join()

    def _items(self) -> Iterator[InFlightFrame]:
        while True:
            item = self.queue.get()
            if item is _END:
                return
            if isinstance(item, _Failed):
                raise item.err
            assert isinstance(item, InFlightFrame)
            yield item

    def _put(self, item: object) -> bool:
        while not self.stop.is_set():
            try:
                self.queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _flush(self, pending: list[InFlightFrame]) -> bool:
        if not pending:
            return True
        batch = list(pending)
        pending.clear()  # perceived at most once, even if perceiving fails
        return all(self._put(p) for p in self.engine.perceive(batch))

    def _run(self) -> None:
        pending: list[InFlightFrame] = []
        n = 0
        try:
            for ahead in self.windows:
                if self.stop.is_set():
                    return
                pending.append(self.engine.observe(ahead))  # (a failure: see below)
                n += 1
                if len(pending) >= self.batch and not self._flush(pending):
                    return
                if self.limit is not None and n >= self.limit:
                    break
            if self._flush(pending):
                self._put(_END)
        except BaseException as err:
            with contextlib.suppress(BaseException):  # (the first error is the one to report)
                self._flush(pending)  # the frames observed before a read error come first
            self._put(_Failed(err))


def run_replay(
    frames: Iterable[Frame],
    engine: ReplayEngine,
    recorder: RunRecorder,
    info: RunInfo,
    sinks: Sequence[ResultSink] = (),
    *,
    max_frames: int | None = None,
    on_frame: Callable[[FrameResult], None] | None = None,
    perceived: Iterable[InFlightFrame] | None = None,
) -> RunSummary:
    """Replay `frames` into the recorder and sinks; Ctrl-C ends it cleanly ('interrupted').
    `perceived`: the frames perceived in another process instead (`ReplayEngine.results`)."""
    # Any other exception closes every sink as 'failed' (the Rerun sink keeps what it logged as
    # `*.incomplete.rrd`) and is re-raised.
    recorder.open(info)
    opened: list[ResultSink] = []
    status: RunStatus = "complete"
    try:
        for s in sinks:
            s.open(info)
            opened.append(s)
        results = contextlib.closing(engine.results(frames, max_frames, perceived))
        with results as stream, _startup_frozen(), _ctrl_c_between_frames() as asked:
            for result in stream:
                t0 = time.perf_counter()
                for s in opened:
                    s.write(result)
                log_ms = (time.perf_counter() - t0) * 1e3
                total = (result.columns.get("latency/frame") or 0.0) + log_ms
                # a new record: the one handed to the sinks (maybe queued) stays as it was
                result = dataclasses.replace(
                    result,
                    columns={**result.columns, "latency/log": log_ms, "latency/total": total},
                )
                recorder.write(result)
                if on_frame is not None:
                    on_frame(result)
                if asked():
                    raise KeyboardInterrupt  # (here: between two frames, nothing half-sent)
    except KeyboardInterrupt:
        status = "interrupted"
        log.warning("interrupted: finishing the outputs with what was replayed")
    except BaseException:
        summary = recorder.finish("failed")
        for s in opened:
            try:
                s.close("failed", summary)
            except Exception:
                log.exception("closing a sink after a failure")
        raise
    summary = recorder.finish(status)
    for s in opened:
        s.close(status, summary)
    recorder.write_metrics(summary)  # with the files the sinks reported
    return summary


@contextlib.contextmanager
def _ctrl_c_between_frames() -> Iterator[Callable[[], bool]]:
    """Ctrl-C during the frames ends the run after the frame being written (the yielded
    function says whether it was pressed); a second Ctrl-C interrupts at once."""
    # A KeyboardInterrupt raised inside a multiprocessing queue's put (the sink's or the
    # perception's child) can leave the queue's lock taken, and closing the sink then waits for
    # ever on it (seen: a replay hung after Ctrl-C). So the signal only asks; the loop stops
    # where nothing is half-sent. Off the main thread, or where SIGINT is ignored (a background
    # job), nothing changes.
    asked: list[bool] = []

    def on_sigint(signum: int, frame: object) -> None:
        if asked:
            raise KeyboardInterrupt
        asked.append(True)
        log.warning("Ctrl-C: stopping after this frame (again to stop at once)")

    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    old = signal.getsignal(signal.SIGINT)
    if old is signal.SIG_IGN or old is None:
        yield lambda: False
        return
    signal.signal(signal.SIGINT, on_sigint)
    try:
        yield lambda: bool(asked)
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def _startup_frozen() -> Iterator[None]:
    """The objects alive before the frames (imports, models, config) kept out of the cyclic
    garbage collector's passes while the frames run, and handed back to it after."""
    # A collection stops every thread (it holds the GIL); the older generations' passes
    # traverse every tracked object, most of them torch's and the models', which the replay
    # never frees. gc.freeze moves what is alive now into the permanent generation (no
    # collection, O(1)); gc.unfreeze at the end makes it collectable again, so a caller that
    # replays many times (tests, a notebook) keeps no garbage for good. Where something is
    # frozen already (the models package imports torch frozen: `lazy.import_frozen`), the
    # frames' start-up objects are frozen on top and left frozen after (gc cannot unfreeze a
    # part), so only cycles of them that die later stay uncollected. Collections off: left so.
    if not gc.isenabled():
        yield
        return
    before = gc.get_freeze_count()
    gc.freeze()
    try:
        yield
    finally:
        if not before:
            gc.unfreeze()


def require_frames(path: Path, frames: Iterator[Frame]) -> tuple[Frame, Iterator[Frame]]:
    """The first frame and an iterator that yields it again first (ReplayError when empty)."""
    try:
        first = next(frames)
    except StopIteration as err:
        raise ReplayError(f"{path}: the recording has no camera frames") from err

    def chained() -> Iterator[Frame]:
        yield first
        yield from frames

    return first, chained()
