"""Where a driver hands its frames: the sink protocol, and a wrapper that logs in a worker thread."""

from __future__ import annotations

from typing import Protocol

from vilam_viz.replay.records import FrameResult, RunInfo, RunStatus, RunSummary

__all__ = ["ResultSink", "ThreadedSink"]


class ResultSink(Protocol):
    """Receives a run's frames (the viz stage's Rerun sink); `close` gets the final summary."""

    def open(self, info: RunInfo) -> None:
        """Start a run (before its first frame)."""

    def write(self, result: FrameResult) -> None:
        """Take one frame's record (in frame order)."""

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """End the run (summary None: it failed before one was made)."""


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
