"""`RrdSink`: one `.rrd` per run under a temporary name, finalised at the final path on a normal
exit or Ctrl-C, and as `<stem>.incomplete.rrd` on any other exception (the old file untouched)."""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path
from types import TracebackType
from typing import Literal

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from vilam_viz.viz.paths import FRAME_TIMELINE, ROS_TIME_TIMELINE, EntityPaths

__all__ = ["APPLICATION_ID", "RrdSink", "set_frame_time"]

log = logging.getLogger(__name__)

APPLICATION_ID = "vilam-viz"


def set_frame_time(rec: rr.RecordingStream, frame: int, stamp_ns: int) -> None:
    """Set both timelines: `frame` (sequence) and `ros_time` (timestamp, ns)."""
    rec.set_time(FRAME_TIMELINE, sequence=int(frame))
    rec.set_time(ROS_TIME_TIMELINE, timestamp=np.datetime64(int(stamp_ns), "ns"))


class RrdSink:
    """Owns a `rr.RecordingStream` saving to `path`; use as a context manager."""

    # `recording_id` defaults to the file's stem; give several files the same application and
    # recording id (with `/runs/<variant>` prefixes) and the viewer merges them onto one timeline.
    # With `deterministic` the wall-clock `log_time` timeline and the start-time property are not
    # written, so a rerun of the same inputs gives the same data.

    def __init__(
        self,
        path: str | Path,
        *,
        application_id: str = APPLICATION_ID,
        recording_id: str | None = None,
        recording_name: str | None = None,
        blueprint: rrb.Blueprint | None = None,
        prefix: str = "",
        deterministic: bool = True,
        flush_tick_s: float = 5.0,
    ) -> None:
        self.path = Path(path)
        self.tmp_path = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self.incomplete_path = self.path.with_name(f"{self.path.stem}.incomplete{self.path.suffix}")
        self.application_id = application_id
        self.recording_id = recording_id or self.path.stem
        self.recording_name = recording_name
        self.blueprint = blueprint
        self.paths = EntityPaths(prefix)
        self.deterministic = deterministic
        self.flush_tick_s = flush_tick_s
        self.last_frame: int | None = None
        self.last_stamp_ns: int | None = None
        self.status: Literal["open", "complete", "interrupted", "failed", "closed"] | None = None
        self._rec: rr.RecordingStream | None = None
        self._digests: dict[str, bytes] = {}

    # lifecycle -----------------------------------------------------------------------------
    def open(self) -> RrdSink:
        """Start the recording stream, saving to the temporary path."""
        if self._rec is not None:
            raise RuntimeError(f"{self.path}: sink already open")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Large chunks: every chunk carries its own Arrow schema (~1.5 KB), so the default 200 ms
        # tick would spend more on the schemas of small scalar chunks than on their data.
        batcher = rr.ChunkBatcherConfig(
            flush_tick=self.flush_tick_s, flush_num_bytes=8 * 1024 * 1024
        )
        rec = rr.RecordingStream(
            self.application_id,
            recording_id=self.recording_id,
            send_properties=not self.deterministic,
            batcher_config=batcher,
        )
        if self.deterministic:
            rr.set_log_time_enabled(False, recording=rec)
        rec.save(self.tmp_path, default_blueprint=self.blueprint)
        if self.recording_name:
            rec.send_recording_name(self.recording_name)
        self._rec = rec
        self.status = "open"
        return self

    @property
    def rec(self) -> rr.RecordingStream:
        """The open recording stream."""
        if self._rec is None:
            raise RuntimeError(f"{self.path}: sink is not open")
        return self._rec

    def set_time(self, frame: int, stamp_ns: int) -> None:
        """Set the `frame` and `ros_time` timelines for everything logged next."""
        set_frame_time(self.rec, frame, stamp_ns)
        self.last_frame, self.last_stamp_ns = int(frame), int(stamp_ns)

    def changed(self, key: str, *values: object) -> bool:
        """True when `values` differ from what was last seen under `key` (arrays by content)."""
        # Lets a caller skip re-logging data that is held between updates (a VLM target repeated
        # until the next annotation): the viewer keeps showing the latest value, and the file stores
        # it once.
        h = hashlib.blake2b(digest_size=16)
        for v in values:
            if isinstance(v, np.ndarray):
                h.update(str((v.shape, v.dtype.str)).encode())
                h.update(np.ascontiguousarray(v).tobytes())
            else:
                h.update(repr(v).encode())
        digest = h.digest()
        if self._digests.get(key) == digest:
            return False
        self._digests[key] = digest
        return True

    def send_blueprint(self, blueprint: rrb.Blueprint) -> None:
        """Embed (or replace) the default blueprint, e.g. once the run's contents are known."""
        self.blueprint = blueprint
        self.rec.send_blueprint(blueprint, make_active=False, make_default=True)

    def close(self, status: Literal["complete", "interrupted", "failed"] = "complete") -> Path:
        """Flush, finalise the file and move it into place; returns where it now is."""
        rec = self.rec
        if status != "complete" and self.last_frame is not None:
            rec.log(
                self.paths.bookmarks,
                rr.TextLog(f"run {status} after frame {self.last_frame}", level="ERROR"),
            )
        rec.flush()
        rec.disconnect()
        self._rec = None
        self.status = status
        if not self.tmp_path.exists():  # RERUN=off: logging disabled, nothing was written
            log.warning(
                "%s: Rerun logging is disabled (RERUN=off); no recording written", self.path
            )
            return self.path
        final = self.incomplete_path if status == "failed" else self.path
        os.replace(self.tmp_path, final)
        if status == "failed":
            log.warning("%s: run failed; what was logged is in %s", self.path, final)
        return final

    def __enter__(self) -> RrdSink:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._rec is None:
            return
        if exc_type is None:
            self.close("complete")
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted")
        else:
            self.close("failed")
