"""The open-loop replay: a Frame stream through the method stack, per-frame metrics, sinks.

Streaming with bounded memory: the engine looks ahead only as far as the human's future path
needs (the planners' horizon, or the look-ahead goal), keeping those few frames' recorded bytes;
each image is decoded once, when its frame is processed. Ctrl-C (KeyboardInterrupt) ends the
loop cleanly: what was replayed is summarised and every sink is closed ('interrupted').
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from vilam_viz.errors import ReplayError
from vilam_viz.metrics import command_error, human_future_path, pairwise_agreement, rollout_frechet
from vilam_viz.planning import PlanResult
from vilam_viz.recording.frame import Frame
from vilam_viz.replay.config import TEACHER_MAP, VLM_MAP, ReplayConfig
from vilam_viz.replay.methods import MethodStack, Observation, recorded_goal
from vilam_viz.replay.results import (
    FrameResult,
    MethodFrame,
    RunInfo,
    RunRecorder,
    RunStatus,
    RunSummary,
)
from vilam_viz.types import Twist2D

__all__ = [
    "Lookahead",
    "ReplayEngine",
    "ResultSink",
    "ThreadedSink",
    "agreement_pairs",
    "run_replay",
]

log = logging.getLogger(__name__)


class ResultSink(Protocol):
    """Receives a run's frames (e.g. the Rerun sink); `close` gets the final summary."""

    def open(self, info: RunInfo) -> None: ...

    def write(self, result: FrameResult) -> None: ...

    def close(self, status: RunStatus, summary: RunSummary) -> None: ...


@dataclass(frozen=True)
class Ahead:
    """A frame and the recorded poses from it up to the look-ahead horizon."""

    frame: Frame
    stamps_ns: np.ndarray  # (K,) strictly increasing, the frame's own first when it has a pose
    poses: np.ndarray  # (K, 3)


class Lookahead:
    """Yields each frame with the poses of the frames up to `horizon_ns` after it.

    Holds only those frames (their recorded bytes; images are decoded later, one at a time),
    so memory is bounded by the horizon, not the recording.
    """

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

    def __iter__(self) -> Iterator[Ahead]:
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
            yield Ahead(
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


def _method_frame(
    plan: PlanResult, human: Twist2D | None, future: Callable[[np.ndarray], np.ndarray]
) -> MethodFrame:
    ok = plan.chosen >= 0
    terms = {k: float(plan.costs[k][plan.chosen]) for k in plan.weights} if ok else {}
    if ok:
        terms["total"] = float(plan.total[plan.chosen])
    dv = dw = None
    if human is not None:
        dv, dw = command_error(plan.command, human)
    fr = None
    if ok:
        human_xy = future(plan.times)
        f = rollout_frechet(plan.trajectories[plan.chosen], human_xy) if len(human_xy) else np.nan
        fr = None if not np.isfinite(f) else float(f)
    return MethodFrame(
        command=plan.command,
        chosen=plan.chosen,
        rollout=plan.trajectories[plan.chosen] if ok else None,
        times=plan.times,
        terms=terms,
        admissible=float(np.mean(plan.admissible)) if len(plan.admissible) else 0.0,
        dv=dv,
        dw=dw,
        frechet=fr,
    )


class ReplayEngine:
    """Turns a Frame stream into FrameResults: goal, maps, plans and per-frame metrics."""

    def __init__(self, cfg: ReplayConfig, stack: MethodStack) -> None:
        self.cfg = cfg
        self.stack = stack
        self.pairs = agreement_pairs(cfg, stack.map_keys)
        self.students = [k for k in stack.map_keys if k not in (TEACHER_MAP, VLM_MAP)]
        horizon = max((p.config.horizon_s for p, _ in stack.planners.values()), default=0.0)
        if cfg.goal.source != "recorded":
            horizon = max(horizon, cfg.goal.future_s)
        horizon = max(horizon, cfg.rerun.human_future_s)
        step_s = min((p.config.step_s for p, _ in stack.planners.values()), default=0.1)
        n = max(2, round(cfg.rerun.human_future_s / step_s))
        self.display_times = np.linspace(cfg.rerun.human_future_s / n, cfg.rerun.human_future_s, n)
        self.horizon_ns = round(horizon * 1e9)
        self._t0: int | None = None
        self._warned_goal = False

    def _goal(self, ahead: Ahead) -> tuple[np.ndarray, str]:
        frame, g = ahead.frame, self.cfg.goal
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

    def process(self, ahead: Ahead) -> FrameResult:
        """One frame: maps and plans from the stack, then the metrics against the human."""
        frame = ahead.frame
        t_start = time.perf_counter()
        if self._t0 is None:
            self._t0 = frame.stamp_ns
        t0 = time.perf_counter()
        rgb = frame.image.rgb()  # decoded once; the stack and the sinks reuse it
        t_decode = (time.perf_counter() - t0) * 1e3
        goal, goal_source = self._goal(ahead)
        obs = Observation.from_frame(
            frame, goal, rgb, fallback_distance=self.cfg.goal.fallback_distance
        )
        step = self.stack.step(obs)

        t_metrics = time.perf_counter()
        have_future = frame.pose is not None and len(ahead.stamps_ns) > 0
        futures: dict[bytes, np.ndarray] = {}

        def future(times: np.ndarray) -> np.ndarray:
            key = times.tobytes()
            if key not in futures:
                futures[key] = (
                    human_future_path(ahead.stamps_ns, ahead.poses, frame.stamp_ns, times)
                    if have_future
                    else np.zeros((0, 2))
                )
            return futures[key]

        human = frame.command
        methods: dict[str, MethodFrame | None] = {}
        cols: dict[str, float | None] = {}
        for m, plan in step.plans.items():
            mf = None if plan is None else _method_frame(plan, human, future)
            methods[m] = mf
            if mf is None:
                continue
            cols[f"{m}/dv"] = mf.dv
            cols[f"{m}/dw"] = mf.dw
            cols[f"{m}/cmd_error"] = None if mf.dv is None or mf.dw is None else mf.dv + mf.dw
            cols[f"{m}/frechet"] = mf.frechet
            cols[f"{m}/admissible"] = mf.admissible
            for term, cost in mf.terms.items():
                cols[f"{m}/cost/{term}"] = cost
        for key, value in pairwise_agreement(step.maps, self.pairs).items():
            cols[f"agreement/{key}"] = value
        vlm_native = step.maps.get(VLM_MAP)
        target_ok = (
            vlm_native is not None
            and float(np.max(vlm_native)) >= self.cfg.bookmarks.min_target_mass
        )
        for s in self.students:
            missed = cols.get(f"agreement/{s}_vs_{VLM_MAP}/missed")
            cols[f"{s}/missed_vlm"] = missed if target_ok else None
        if step.vlm is not None:
            cols["vlm/age_s"] = step.vlm.age_s
        human_future = future(self.display_times)
        lat = {f"latency/{k}": v for k, v in step.latency_ms.items()}
        lat["latency/decode"] = t_decode
        lat["latency/metrics"] = (time.perf_counter() - t_metrics) * 1e3
        cols.update(lat)
        events = [
            ("all_inadmissible", f"{m}: no admissible candidate; {p.reason}")
            for m, p in step.plans.items()
            if p is not None and p.chosen < 0
        ]
        result = FrameResult(
            index=frame.index,
            stamp_ns=frame.stamp_ns,
            time_s=(frame.stamp_ns - self._t0) * 1e-9,
            frame=frame,
            camera=obs.camera,
            pose=frame.pose,
            human=human,
            human_future=human_future,
            human_future_times=self.display_times[: len(human_future)],
            goal=goal,
            goal_source=goal_source,
            step=step,
            methods=methods,
            columns=cols,
            events=events,
        )
        cols["latency/frame"] = (time.perf_counter() - t_start) * 1e3
        return result

    def results(self, frames: Iterable[Frame]) -> Iterator[FrameResult]:
        for ahead in Lookahead(frames, self.horizon_ns):
            yield self.process(ahead)


class ThreadedSink:
    """Runs another sink's `write` and `close` in a worker thread, so logging overlaps the next
    frame's models and planners (torch and the Rerun SDK's native calls release the GIL; on two
    cores the two then run side by side). `close` also runs there, because Rerun keeps the
    current time per thread. A bounded queue keeps memory flat; `close` drains it first. An
    exception in the worker is re-raised in the caller at the next `write` or at `close`.
    """

    def __init__(self, sink: ResultSink, maxsize: int = 3) -> None:
        import queue
        import threading

        self.sink = sink
        self._q: queue.Queue[tuple[str, object, object]] = queue.Queue(maxsize=maxsize)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="replay-sink", daemon=True)

    def _work(self) -> None:
        while True:
            kind, a, b = self._q.get()
            try:
                if kind == "write" and self._error is None:
                    self.sink.write(a)  # type: ignore[arg-type]
                elif kind == "close":
                    self.sink.close(a, b)  # type: ignore[arg-type]
                    return
            except BaseException as err:
                self._error = self._error or err
                if kind == "close":
                    return

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def open(self, info: RunInfo) -> None:
        self.sink.open(info)
        self._thread.start()

    def write(self, result: FrameResult) -> None:
        self._raise()
        self._q.put(("write", result, None))

    def close(self, status: RunStatus, summary: RunSummary) -> None:
        if self._thread.is_alive():
            self._q.put(("close", status, summary))
            self._thread.join()
        else:
            self.sink.close(status, summary)
        self._raise()


def run_replay(
    frames: Iterable[Frame],
    engine: ReplayEngine,
    recorder: RunRecorder,
    info: RunInfo,
    sinks: Sequence[ResultSink] = (),
    *,
    max_frames: int | None = None,
    on_frame: Callable[[FrameResult], None] | None = None,
) -> RunSummary:
    """Replay `frames` into the recorder and sinks; Ctrl-C ends it cleanly ('interrupted').

    Any other exception closes every sink as 'failed' (the Rerun sink keeps what it logged as
    `*.incomplete.rrd`) and is re-raised.
    """
    recorder.open(info)
    opened: list[ResultSink] = []
    status: RunStatus = "complete"
    try:
        for s in sinks:
            s.open(info)
            opened.append(s)
        for n, result in enumerate(engine.results(frames), start=1):
            t0 = time.perf_counter()
            for s in opened:
                s.write(result)
            log_ms = (time.perf_counter() - t0) * 1e3
            result.columns["latency/log"] = log_ms
            result.columns["latency/total"] = (result.columns.get("latency/frame") or 0.0) + log_ms
            recorder.write(result)
            if on_frame is not None:
                on_frame(result)
            if max_frames is not None and n >= max_frames:
                break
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
