"""Where a driver hands its frames: the sink protocol, and wrappers that log in a worker thread
or in a child process."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import pickle
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from vilam_viz.core.child import child_started, main_hidden, portable_error, sigint_ignored
from vilam_viz.core.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.errors import ReplayError

if TYPE_CHECKING:
    from vilam_viz.recording.writer import WriteFormat

__all__ = [
    "HELD_MIN_BYTES",
    "MATCH_MIN_BYTES",
    "ProcessSink",
    "RecordPacker",
    "RecordUnpacker",
    "RecordingSink",
    "ResultSink",
    "SinkFactory",
    "TeeSink",
    "ThreadedSink",
]


class ResultSink(Protocol):
    """Receives a run's frames (the viz stage's Rerun sink); `close` gets the final summary."""

    def open(self, info: RunInfo) -> None:
        """Start a run (before its first frame)."""

    def write(self, result: FrameResult) -> None:
        """Take one frame's record (in frame order)."""

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """End the run (summary None: it failed before one was made)."""


class TeeSink:
    """Hands every call to several sinks in order (a closed loop's `.rrd` and its recording)."""

    def __init__(self, sinks: Sequence[ResultSink]) -> None:
        self.sinks = list(sinks)

    def open(self, info: RunInfo) -> None:
        """Open every sink."""
        for s in self.sinks:
            s.open(info)

    def write(self, result: FrameResult) -> None:
        """Give the record to every sink."""
        for s in self.sinks:
            s.write(result)

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """Close every sink (all of them, even when one fails; the first error is re-raised)."""
        first: BaseException | None = None
        for s in self.sinks:
            try:
                s.close(status, summary)
            except BaseException as err:
                first = first or err
        if first is not None:
            raise first


class RecordingSink:
    """Writes a run's frames back out as a recording (ROS 1 bag by default): image, camera
    info, odometry, scan, goal and ground truth as the frame holds them, and as its command the
    one applied in closed loop. A closed loop's own states become training data (DAgger: the
    states the learner reaches, labelled afterwards by `vilam-viz annotate`)."""

    # Written to a temporary name and moved into place at a 'complete' close; a failed or
    # interrupted run leaves no recording (an existing file is kept).

    def __init__(self, path: Path, fmt: WriteFormat = "ros1", jpeg_quality: int = 80) -> None:
        self.path = Path(path)
        self.fmt = fmt
        self.jpeg_quality = jpeg_quality
        self._writer: Any = None

    def open(self, info: RunInfo) -> None:
        """Start the recording."""
        from vilam_viz.recording.writer import RecordingWriter

        self._writer = RecordingWriter(self.path, self.fmt, jpeg_quality=self.jpeg_quality).open()

    def write(self, result: FrameResult) -> None:
        """Write the record's frame, its command the applied one (None at the final state)."""
        if self._writer is None:
            raise ReplayError(f"{self.path}: recording sink written before open")
        cmd = result.applied
        self._writer.write_frame(
            dataclasses.replace(result.frame, command=cmd, command_stale=False)
            if cmd is not None
            else result.frame
        )

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """Finish the file on a complete run (its path goes into the summary), else drop it."""
        w, self._writer = self._writer, None
        if w is None:
            return
        if status != "complete":
            w.abort()
            return
        path = w.close()
        if summary is not None:
            summary.paths["recording"] = str(path)


class ThreadedSink:
    """Runs another sink's `write` and `close` in a worker thread, so logging overlaps the next
    frame's models and planners."""

    # Torch and the Rerun SDK's native calls release the GIL: on two cores both run side by side.
    # `close` also runs there, because Rerun keeps the current time per thread. A bounded queue
    # keeps memory flat; `close` drains it first. An exception in the worker is re-raised in the
    # caller at the next `write` or at `close`.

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
        """Open the wrapped sink and start the worker."""
        self.sink.open(info)
        self._thread.start()

    def write(self, result: FrameResult) -> None:
        """Queue a record (re-raises the worker's error, if any)."""
        self._raise()
        self._q.put(("write", result, None))

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """Drain the queue and close the wrapped sink in the worker."""
        if self._thread.is_alive():
            self._q.put(("close", status, summary))
            self._thread.join()
        else:
            self.sink.close(status, summary)
        self._raise()


# Builds a run's sinks in the sink process: (run directory, config) -> sinks (picklable by name).
SinkFactory = Callable[[Path, Any], Sequence[ResultSink]]


class ProcessSink:
    """Runs the sinks `make_sinks(out_dir, cfg)` builds in a child process, so their logging
    runs beside the replay on its own core (no shared GIL); records are sent pickled, in order."""

    # A bounded queue keeps memory flat (the child imports its modules while the first frames
    # queue). The child is started with Ctrl-C ignored (a terminal sends it to the whole process
    # group): the replay closes it with 'interrupted' like any sink. It exits by itself when the
    # replay is killed. `close` waits for it and copies the paths its sinks put in the summary
    # (the `.rrd`); an exception in the child is re-raised in the caller at the next `write` or
    # at `close`. The replay starts it before loading its models, so the child's imports and
    # sink set-up overlap them; `cancel` ends one whose run failed before opening it. A record
    # travels with its image in the recorded encoding only (`_as_recorded`), and its large arrays
    # that the record before carried too, bitwise the same (the planners' shared rollout grid
    # while the velocity window holds, the VLM target between annotations), as references to the
    # child's copy (`RecordPacker`): 0.47 -> ~0.16 MB pickled a record on the 60 s recording.

    def __init__(self, make_sinks: SinkFactory, out_dir: Path, cfg: Any, maxsize: int = 32) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        # the child finds `make_sinks` by its module's name; the parent's script is not run again
        # there unless `make_sinks` (or what it wraps, e.g. a functools.partial's function)
        # refers to it: its pickle names `__main__`
        main_free = b"__main__" not in pickle.dumps(make_sinks)
        hidden = main_hidden() if main_free else contextlib.nullcontext()
        with sigint_ignored(), hidden:  # SIGINT's disposition passes to the child through exec
            self._q: Any = ctx.Queue(maxsize)
            self._back: Any = ctx.Queue()
            self._proc = ctx.Process(
                target=_sink_process,
                args=(make_sinks, str(out_dir), cfg, self._q, self._back, os.getpid()),
                name="replay-sink",
                daemon=True,
            )
            self._proc.start()
        self._q.cancel_join_thread()  # never hang at exit on a child that is gone
        self._packer = RecordPacker()
        self._opened = False
        self._closed = False

    @staticmethod
    def usable(make_sinks: object) -> bool:
        """Whether `make_sinks` can travel to a child process (a module-level function)."""
        try:
            pickle.dumps(make_sinks)
        except Exception:
            return False
        return True

    def _poll(self) -> None:
        import queue

        try:
            kind, payload = self._back.get_nowait()
        except queue.Empty:
            return
        if kind == "error":
            raise payload

    def _put(self, item: tuple[str, object, object]) -> None:
        import queue

        while True:
            if not self._proc.is_alive():
                self._poll()
                code = self._proc.exitcode
                raise ReplayError(f"the sink process ended (exit code {code})")
            try:
                self._q.put(item, timeout=1.0)
                return
            except queue.Full:
                continue

    def open(self, info: RunInfo) -> None:
        """Open the child's sinks (their errors come back at the next `write` or `close`)."""
        self._opened = True
        self._put(("open", info, None))

    def write(self, result: FrameResult) -> None:
        """Queue a record for the child (re-raises its error, if any), its image as recorded."""
        self._poll()
        self._put(("write", self._packer.dumps(_as_recorded(result)), None))

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """Close the child's sinks, wait for it, and take back the paths they reported."""
        import queue

        if self._closed:
            return
        self._closed = True
        error: BaseException | None = None
        if self._proc.is_alive():
            self._put(("close", status, summary))
            while True:
                try:
                    kind, payload = self._back.get(timeout=1.0)
                except queue.Empty:
                    if not self._proc.is_alive():
                        error = ReplayError(f"the sink process ended ({self._proc.exitcode})")
                        break
                    continue
                if kind == "error":
                    error = error or payload
                    continue
                if summary is not None:
                    summary.paths.update(payload)
                break
        self._proc.join(30)
        if error is not None:
            raise error

    def cancel(self) -> None:
        """End the child of a run that failed before its sinks opened (it has written nothing:
        it is terminated); opened, it is closed as 'failed'; closed already, nothing."""
        if self._closed:
            return
        if self._opened:
            self.close("failed", None)
            return
        self._closed = True
        self._proc.terminate()
        self._proc.join(30)


# Arrays smaller than this travel as they are (a reference saves less than its look-up costs);
# this large, an array is also matched by content, not only as the same object (the VLM target's
# map is a new array of the same values at every frame between annotations).
HELD_MIN_BYTES = 4096
MATCH_MIN_BYTES = 16384


class _Held(NamedTuple):
    array: np.ndarray  # the parent's array (kept alive: its id stays its own)
    bits: np.ndarray  # a copy of its values when sent (what the child holds)
    fortran: bool  # pickled in Fortran order (numpy's pickle: F- but not C-contiguous)


def _held_array(key: int) -> np.ndarray:
    """Stands for an array the sink process already holds (resolved by `RecordUnpacker`)."""
    raise ReplayError(f"held array {key} read outside the sink process's unpickler")


def _heldable(a: np.ndarray) -> bool:
    return a.nbytes >= HELD_MIN_BYTES and a.dtype.kind in "biuf" and a.itemsize in (1, 2, 4, 8)


def _same_bits(a: np.ndarray, held: _Held) -> bool:
    """Whether `a` pickles to what `held` was sent as: shape, dtype, order and every bit
    (compared as unsigned integers: -0.0 is not 0.0, a NaN is equal to the same NaN)."""
    b = held.bits
    if a.shape != b.shape or a.dtype != b.dtype or bool(a.flags.fnc) != held.fortran:
        return False
    u = np.dtype(f"u{a.itemsize}")
    return bool(np.array_equal(a.view(u), b.view(u)))


class _PackPickler(pickle.Pickler):
    """Pickles a record, its arrays held by the child as references (`RecordPacker`)."""

    # `reducer_override` is called back for the ~130 objects of non-builtin types of a record
    # (`persistent_id` would be for each of its ~2000 objects: about 0.5 ms more; a dispatch
    # table entry for arrays measured slower than this)

    def __init__(self, file: io.BytesIO, packer: RecordPacker) -> None:
        super().__init__(file, pickle.DEFAULT_PROTOCOL)  # multiprocessing's
        self.packer = packer

    def reducer_override(self, obj: Any) -> Any:
        """A held array as `_held_array(key)`; everything else as pickle does."""
        # once per object: the memo comes first
        if type(obj) is not np.ndarray or not _heldable(obj):
            return NotImplemented
        key = self.packer.match(obj)
        if key is None:
            return NotImplemented  # pickled here in full; the child keeps it
        return _held_array, (key,)


class RecordPacker:
    """Pickles the records a `ProcessSink` sends: an array of at least `HELD_MIN_BYTES` that
    the record before carried too (the same object, or at `MATCH_MIN_BYTES` and more the same
    values), bitwise the same, travels as a reference to the child's copy (`RecordUnpacker`)."""

    # What a record sends is pickled as multiprocessing would (the same protocol; the arrays it
    # sends in full are pickled where they stand), then, with the same pickler (its memo: the
    # arrays themselves by reference), the keys of the arrays the child holds from now on: the
    # new ones and those referred to. Both sides then drop the rest, so at most one record's
    # arrays are held. The values of a held array are compared with a copy taken when it was
    # sent, so one changed in place travels again. Within a record two distinct arrays stay two
    # distinct arrays in the child, one array referred to twice stays one (pickle's memo).

    def __init__(self) -> None:
        self._held: dict[int, _Held] = {}  # by key: the arrays the child holds
        self._by_id: dict[int, int] = {}  # id of a held array -> its key
        self._next = 0
        self._used: dict[int, _Held] = {}  # the record being pickled: what the child will hold
        self._new: list[tuple[int, np.ndarray]] = []

    def match(self, a: np.ndarray) -> int | None:
        """The key of the held array `a` travels as (None: it travels in full, kept from now)."""
        key = self._by_id.get(id(a))
        if key is not None and key not in self._used:
            held = self._held[key]
            if held.array is a and _same_bits(a, held):
                self._used[key] = held
                return key
        if a.nbytes >= MATCH_MIN_BYTES:
            for key, held in self._held.items():
                if key not in self._used and _same_bits(a, held):
                    self._used[key] = _Held(a, held.bits, held.fortran)
                    return key
        key, self._next = self._next, self._next + 1
        self._used[key] = _Held(a, a.copy(order="K"), bool(a.flags.fnc))
        self._new.append((key, a))
        return None

    def dumps(self, obj: object) -> bytes:
        """`obj` pickled for the child, its held arrays as references."""
        self._used, self._new = {}, []
        buf = io.BytesIO()
        pickler = _PackPickler(buf, self)
        pickler.dump(obj)
        pickler.dump((self._new, sorted(self._used)))
        self._held, self._used, self._new = self._used, {}, []
        self._by_id = {id(h.array): k for k, h in self._held.items()}
        return buf.getvalue()


class _HeldUnpickler(pickle.Unpickler):
    def __init__(self, file: io.BytesIO, held: dict[int, np.ndarray]) -> None:
        super().__init__(file)
        self.held = held

    def find_class(self, module: str, name: str) -> Any:
        """`_held_array` resolved to the held arrays; every other name as pickle does."""
        if module == __name__ and name == "_held_array":
            return self.held.__getitem__
        return super().find_class(module, name)


class RecordUnpacker:
    """The child's side of `RecordPacker`: the records back, their held arrays shared between
    records (read-only: one array may be seen by several records' sinks)."""

    def __init__(self) -> None:
        self._held: dict[int, np.ndarray] = {}

    def loads(self, data: bytes) -> Any:
        """The object `RecordPacker.dumps` pickled."""
        unpickler = _HeldUnpickler(io.BytesIO(data), self._held)
        obj = unpickler.load()
        new, keys = unpickler.load()
        for _, a in new:
            a.setflags(write=False)
        held = {**self._held, **dict(new)}
        self._held = {k: held[k] for k in keys}
        return obj


def _as_recorded(result: FrameResult) -> FrameResult:
    """`result` whose image travels in its recorded encoding only: the decoded pixels (a
    640x480 image: 0.9 of the record's 1.4 MB pickled) are left for the child to decode again
    if it needs them (`LazyImage.rgb`: the same pixels); a raw image is kept as it is."""
    lean = result.frame.image.encoded_only()
    if lean is result.frame.image:
        return result
    return dataclasses.replace(result, frame=dataclasses.replace(result.frame, image=lean))


def _sink_process(
    make_sinks: SinkFactory, out_dir: str, cfg: Any, q: Any, back: Any, parent: int
) -> None:
    """The child: build the sinks, then open / write / close them as the parent asks."""
    import queue

    child_started(parent)
    opened: list[ResultSink] = []
    unpacker = RecordUnpacker()
    failed = False
    try:
        sinks = list(make_sinks(Path(out_dir), cfg))
    except BaseException as err:
        back.put(("error", portable_error(err, "sink process")))
        sinks, failed = [], True
    while True:
        try:
            kind, a, b = q.get(timeout=1.0)
        except queue.Empty:
            continue
        except (EOFError, OSError):  # the replay's end of the queue is gone
            return
        try:
            if kind == "open" and not failed:
                for s in sinks:
                    s.open(a)
                    opened.append(s)
            elif kind == "write" and not failed:
                record = unpacker.loads(a)
                for s in opened:
                    s.write(record)
            elif kind == "close":
                for s in opened:
                    s.close(a, b)
                back.put(("closed", dict(b.paths) if b is not None else {}))
                return
        except BaseException as err:
            failed = True
            back.put(("error", portable_error(err, "sink process")))
            if kind == "close":
                back.put(("closed", dict(b.paths) if b is not None else {}))
                return
