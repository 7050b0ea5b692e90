"""A long replay's perception in a child process (`pipeline.perception_process`): decoding, the
models, the VLM target and the probe labels beside the planners, on their own GIL."""

# With the look-ahead thread (`engine._Prefetch`) the perception and the planners share one
# interpreter: both are mostly short numpy, torch and OpenCV calls, and every call that releases
# the GIL waits to take it back from the other thread (py-spy: the planners' bilinear look-ups
# took 3x their time alone). Here the child reads the recording itself (the same parts, the same
# config), builds the models and the VLM target (`run.build_stack`), and sends each batch of
# perceived frames in order; the replay's process plans them and never loads the models. What a
# frame needs to be planned travels: its window of poses, the frame with its image in the
# recorded encoding only, the observation without pixels (the planners read the camera model,
# not the image), the maps, the VLM target and the probe labels: about 0.13 MB a frame. The
# results are the same as with the thread: the same models on the same batches.

from __future__ import annotations

import contextlib
import dataclasses
import queue
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vilam_viz.core.child import child_started, main_hidden, portable_error, sigint_ignored
from vilam_viz.errors import ReplayError

if TYPE_CHECKING:
    from vilam_viz.core.stack import MethodStack
    from vilam_viz.models.factory import MapKind
    from vilam_viz.replay.config import ReplayConfig
    from vilam_viz.replay.engine import InFlightFrame

__all__ = ["PerceptionProcess", "StackBuilder", "StackOutline"]

# Builds the child's stack, `run.build_stack` (a module-level function: it travels by name):
# (config, VLM source, methods, the recording's parts) -> the stack
StackBuilder = Callable[[Any, Any, Sequence[str], Any], "MethodStack"]

_NO_PIXELS = np.zeros((0, 0, 3), dtype=np.uint8)
_NO_PIXELS.setflags(write=False)


@dataclass(frozen=True)
class StackOutline:
    """What the replay's process needs of the child's stack to plan: the methods it computes
    (students left out with their methods), each model map's kind, and the stack's notes."""

    methods: list[str]
    map_kinds: dict[str, MapKind]
    notes: list[str]


class PerceptionProcess:
    """Perceives the recording's frames in a child process, batch by batch, in order."""

    # Started as soon as the replay knows its methods, so the child's imports and model loading
    # overlap the replay's own start-up; `outline` waits for its stack. A bounded queue keeps
    # memory flat. Ctrl-C is left to the replay (the child ignores it) and `close` ends the
    # child; it exits by itself when the replay is killed. An error in the child (a damaged
    # frame, a model that does not load) comes back in order, after the frames before it.

    def __init__(
        self,
        recording: Path | Sequence[Path],
        cfg: ReplayConfig,
        source: str,
        methods: Sequence[str],
        build: StackBuilder,
        maxsize: int = 4,
    ) -> None:
        import multiprocessing
        import os

        ctx = multiprocessing.get_context("spawn")
        parts: Any = str(recording) if isinstance(recording, Path) else [str(p) for p in recording]
        with sigint_ignored(), main_hidden():
            self._q: Any = ctx.Queue(maxsize)
            self._stop: Any = ctx.Event()
            self._proc = ctx.Process(
                target=_perceive,
                args=(parts, cfg, source, list(methods), build, self._q, self._stop, os.getpid()),
                name="replay-perception",
                daemon=True,
            )
            self._proc.start()
        self._closed = False

    def _get(self) -> tuple[str, Any]:
        while True:
            try:
                item: tuple[str, Any] = self._q.get(timeout=1.0)
                return item
            except queue.Empty:
                if not self._proc.is_alive():
                    with contextlib.suppress(queue.Empty):
                        item = self._q.get(timeout=0.5)  # what it sent before it ended
                        return item
                    raise ReplayError(
                        f"the perception process ended (exit code {self._proc.exitcode})"
                    ) from None

    def outline(self) -> StackOutline:
        """The child's stack, once its models are loaded (its error, if building it failed)."""
        kind, payload = self._get()
        if kind == "error":
            raise payload
        if kind != "ready":
            raise ReplayError(f"the perception process sent {kind!r} before its stack")
        assert isinstance(payload, StackOutline)
        return payload

    def frames(self) -> Iterator[InFlightFrame]:
        """The perceived frames in order, up to `max_frames`; the child's error where it was."""
        while True:
            kind, payload = self._get()
            if kind == "frames":
                yield from payload
            elif kind == "end":
                return
            elif kind == "error":
                raise payload
            else:
                raise ReplayError(f"the perception process sent {kind!r}")

    def close(self) -> None:
        """Stop the child and wait for it (it is terminated if it does not stop in 10 s)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        for _ in range(100):  # unblock a child waiting on a full queue, until it exits
            if not self._proc.is_alive():
                break
            with contextlib.suppress(queue.Empty, EOFError, OSError):
                self._q.get(timeout=0.1)
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join(10)
        self._q.cancel_join_thread()


def _lean(p: InFlightFrame) -> InFlightFrame:
    """`p` as it travels to the replay's process: its image in the recorded encoding only and
    its observation without pixels (planning reads neither; a sink decodes the frame's bytes
    again if it needs the pixels, `LazyImage.rgb`: the same pixels)."""
    frame = p.window.frame
    window = dataclasses.replace(
        p.window, frame=dataclasses.replace(frame, image=frame.image.encoded_only())
    )
    return dataclasses.replace(p, window=window, obs=dataclasses.replace(p.obs, rgb=_NO_PIXELS))


def _perceive(
    parts: Any,
    cfg: ReplayConfig,
    source: str,
    methods: list[str],
    build: StackBuilder,
    q: Any,
    stop: Any,
    parent: int,
) -> None:
    """The child: build the stack, then observe and perceive every frame, batch by batch."""
    from vilam_viz.recording import open_recording
    from vilam_viz.replay.engine import Lookahead, ReplayEngine

    child_started(parent)
    paths = Path(parts) if isinstance(parts, str) else [Path(p) for p in parts]

    def put(item: tuple[str, Any]) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    pending: list[InFlightFrame] = []
    engine: ReplayEngine | None = None
    try:
        stack = build(cfg, source, methods, paths)
        outline = StackOutline(stack.methods, dict(stack.map_kinds), list(stack.notes))
        if not put(("ready", outline)):
            return
        with open_recording(paths, cfg.recording) as rec:
            final = rec.final_pose() if cfg.goal.source == "final" else None
            engine = ReplayEngine(cfg, stack, final_pose=None if final is None else final[1])
            batch, limit = max(1, cfg.pipeline.batch_frames), cfg.max_frames
            for n, ahead in enumerate(Lookahead(rec.frames(), engine.horizon_ns), start=1):
                if stop.is_set():
                    return
                pending.append(engine.observe(ahead))
                if len(pending) >= batch:
                    done, pending = engine.perceive(pending), []
                    if not put(("frames", [_lean(p) for p in done])):
                        return
                if limit is not None and n >= limit:
                    break
            if pending:
                done, pending = engine.perceive(pending), []
                if not put(("frames", [_lean(p) for p in done])):
                    return
        put(("end", None))
    except BaseException as err:
        with contextlib.suppress(BaseException):  # the frames observed before a read error first
            if pending and engine is not None:
                put(("frames", [_lean(p) for p in engine.perceive(pending)]))
        put(("error", portable_error(err, "perception process")))
