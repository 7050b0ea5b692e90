"""The append-only annotation cache (JSON Lines) and the held-annotation lookup that replay and
training use."""

# One line per answer, keyed by (recording_id, stamp_ns, prompt_version, model). Each line is
# written with a single `os.write` of the complete line on an O_APPEND descriptor, so a killed
# process never leaves half a line in the page cache; data is fsync'd at most every `fsync_every_s`
# and on close (for power loss; fsync per line would cap the rate at a few hundred lines/s). Should
# a torn last line appear anyway (power loss, a full disk), readers ignore it and the writer
# truncates it away before appending. Failures are lines too (with the answer text), so nothing is
# asked twice without a trace. The API key is never part of a record.

from __future__ import annotations

import bisect
import fcntl
import json
import logging
import os
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

from vilam_viz.errors import VlmError
from vilam_viz.vlm.frontiers import FrontierScores

log = logging.getLogger(__name__)

SCHEMA = 1
Source = Literal["oracle", "openai"]
# Failures that say nothing about the frame (the endpoint was down): not counted towards
# `max_answer_attempts`, so a later run asks again.
TRANSPORT_KINDS = frozenset({"transport"})


class AnnotationKey(NamedTuple):
    recording_id: str
    stamp_ns: int
    prompt_version: str
    model: str


@dataclass(frozen=True)
class Annotation:
    """One answer (or one failed attempt) for one frame."""

    recording_id: str
    stamp_ns: int
    prompt_version: str
    model: str
    source: Source  # "oracle" (ground truth stand-in) or "openai" (a real VLM endpoint)
    ok: bool
    scores: FrontierScores | None = None
    reasoning: str = ""
    error_kind: str | None = None  # malformed, out_of_range, empty, refusal, bad_request, transport
    error: str | None = None
    text: str | None = None  # the raw answer, kept on failures
    attempt: int = 1
    requests: int = 0  # HTTP requests this attempt made (retries included); 0 for the oracle
    latency_s: float = 0.0
    settings: str = ""  # hash of the geometry/prompt/oracle settings that produced it
    created: float = field(default_factory=time.time)

    @property
    def key(self) -> AnnotationKey:
        """What identifies the annotation (recording, time, prompt version, model)."""
        return AnnotationKey(self.recording_id, self.stamp_ns, self.prompt_version, self.model)

    def to_line(self) -> bytes:
        """The record as one JSON line of the cache."""
        d: dict[str, Any] = {"schema": SCHEMA, **asdict(self)}
        d["scores"] = self.scores.as_dict() if self.scores is not None else None
        # ensure_ascii: no raw U+2028 or other line separators can split a record
        return (json.dumps(d, ensure_ascii=True, separators=(",", ":")) + "\n").encode("ascii")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Annotation:
        """A record from one parsed cache line."""
        s = d.get("scores")
        return cls(
            recording_id=str(d["recording_id"]),
            stamp_ns=int(d["stamp_ns"]),
            prompt_version=str(d["prompt_version"]),
            model=str(d["model"]),
            source=d["source"],
            ok=bool(d["ok"]),
            scores=FrontierScores(float(s["left"]), float(s["center"]), float(s["right"]))
            if s is not None
            else None,
            reasoning=str(d.get("reasoning", "")),
            error_kind=d.get("error_kind"),
            error=d.get("error"),
            text=d.get("text"),
            attempt=int(d.get("attempt", 1)),
            requests=int(d.get("requests", 0)),
            latency_s=float(d.get("latency_s", 0.0)),
            settings=str(d.get("settings", "")),
            created=float(d.get("created", 0.0)),
        )


def read_annotations(path: Path) -> tuple[list[Annotation], int, bool]:
    """All records in `path`, the number of unreadable lines skipped, and whether the last line
    was truncated (a killed writer). Does not modify the file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return [], 0, False
    except OSError as err:
        raise VlmError(f"{path}: cannot read annotations ({err.strerror})") from err
    truncated = bool(data) and not data.endswith(b"\n")
    lines = data.split(b"\n")
    if truncated:
        lines = lines[:-1]
    out: list[Annotation] = []
    bad = 0
    for line in lines:
        if not line.strip():
            continue
        try:
            out.append(Annotation.from_dict(json.loads(line)))
        except (ValueError, KeyError, TypeError):
            bad += 1
    if bad:
        log.warning("%s: skipped %d unreadable annotation line(s)", path, bad)
    return out, bad, truncated


class AnnotationCache:
    """The writer's view of an annotation file: what is done, what failed, and `append`.

    Opening takes an exclusive lock (one annotate run per file) and cuts off a truncated last
    line left by a killed run. Thread-safe: workers append concurrently.
    """

    def __init__(
        self,
        path: Path,
        fsync_every_s: float | None = 1.0,
        on_first_append: Callable[[], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self.fsync_every_s = fsync_every_s  # None: never fsync (the OS flushes eventually)
        self._last_sync = time.monotonic()
        self._lock = threading.Lock()
        # called once, before the first line this run writes (the config beside the cache), so
        # a run refused before it asks anything leaves no file behind
        self._on_first_append = on_first_append
        self.appended = 0
        self._created = not self.path.exists()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        except OSError as err:
            raise VlmError(f"{self.path}: cannot open annotation cache ({err.strerror})") from err
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(self._fd)
            raise VlmError(f"{self.path}: another annotate run is writing this file") from err
        records, self.bad_lines, truncated = read_annotations(self.path)
        if truncated:
            size = os.fstat(self._fd).st_size
            with open(self.path, "rb") as fh:
                data = fh.read()
            keep = data.rfind(b"\n") + 1
            os.ftruncate(self._fd, keep)
            log.warning(
                "%s: removed a truncated last line (%d bytes) left by an interrupted run",
                self.path,
                size - keep,
            )
        self.repaired_tail = truncated
        self._ok: dict[AnnotationKey, Annotation] = {}
        self._failures: Counter[AnnotationKey] = Counter()
        self._settings: dict[tuple[str, str], set[str]] = defaultdict(set)
        self.records = 0
        for rec in records:
            self._index(rec)

    def _index(self, rec: Annotation) -> None:
        self.records += 1
        self._settings[(rec.model, rec.prompt_version)].add(rec.settings)
        if rec.ok:
            self._ok.setdefault(rec.key, rec)
        elif rec.error_kind not in TRANSPORT_KINDS:
            self._failures[rec.key] += 1

    def append(self, rec: Annotation) -> None:
        """Write one complete line (a single os.write on O_APPEND) and index it."""
        line = rec.to_line()
        with self._lock:
            if self._on_first_append is not None:
                first, self._on_first_append = self._on_first_append, None
                first()
            self.appended += 1
            view = memoryview(line)
            while view:  # a regular file writes it all at once; loop only for a short write
                n = os.write(self._fd, view)
                view = view[n:]
            now = time.monotonic()
            if self.fsync_every_s is not None and now - self._last_sync >= self.fsync_every_s:
                os.fsync(self._fd)
                self._last_sync = now
            self._index(rec)

    def get(self, key: AnnotationKey) -> Annotation | None:
        """The successful annotation for `key`, if any."""
        return self._ok.get(key)

    def failures(self, key: AnnotationKey) -> int:
        """Counted (non-transport) failed attempts for `key`."""
        return self._failures[key]

    def settings_for(self, model: str, prompt_version: str) -> set[str]:
        """Settings hashes already present for this model and prompt version."""
        return set(self._settings.get((model, prompt_version), set()))

    @property
    def n_ok(self) -> int:
        """How many successful annotations the cache holds."""
        return len(self._ok)

    def entries(
        self, recording_id: str
    ) -> tuple[dict[AnnotationKey, Annotation], dict[AnnotationKey, int]]:
        """One recording's successful annotations and counted failures (what a worker that
        annotates it elsewhere needs to skip the frames already done)."""
        ok = {k: a for k, a in self._ok.items() if k.recording_id == recording_id}
        failed = {k: n for k, n in self._failures.items() if k.recording_id == recording_id}
        return ok, failed

    def close(self) -> None:
        """Release the cache file (removed again when this run created it and wrote nothing)."""
        if self._fd >= 0:
            if self._created and self.appended == 0 and os.fstat(self._fd).st_size == 0:
                self.path.unlink(missing_ok=True)  # still holding the lock: no one else has it
            elif self.fsync_every_s is not None:
                os.fsync(self._fd)
            os.close(self._fd)  # releases the lock
            self._fd = -1

    def __enter__(self) -> AnnotationCache:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class HeldAnnotation:
    """The newest annotation at or before a query time, and how old it is then."""

    annotation: Annotation
    age_ns: int

    @property
    def age_s(self) -> float:
        """How old the held annotation is, s."""
        return self.age_ns * 1e-9

    def is_stale(self, max_age_s: float) -> bool:
        """Whether it is older than `max_age_s`."""
        return self.age_s > max_age_s


class AnnotationStore:
    """Read-only lookup of successful annotations (for replay and training).

    `lookup(recording_id, t)` returns the annotation held at time t: the newest one at or
    before t, with its age, so a consumer can mark it stale.
    """

    def __init__(self, records: list[Annotation]) -> None:
        groups: dict[tuple[str, str, str], dict[int, Annotation]] = defaultdict(dict)
        for rec in records:
            if rec.ok:
                groups[(rec.recording_id, rec.model, rec.prompt_version)].setdefault(
                    rec.stamp_ns, rec
                )
        self._stamps: dict[tuple[str, str, str], list[int]] = {}
        self._recs: dict[tuple[str, str, str], list[Annotation]] = {}
        for k, by_stamp in groups.items():
            stamps = sorted(by_stamp)
            self._stamps[k] = stamps
            self._recs[k] = [by_stamp[s] for s in stamps]

    @classmethod
    def load(cls, path: Path) -> AnnotationStore:
        """Read an annotation file (tolerating a truncated last line; the file is not touched)."""
        records, _, _ = read_annotations(path)
        if not records and not Path(path).exists():
            raise VlmError(
                f"{path}: no such annotation file (write it with `vilam-viz annotate RECORDING "
                "--out FILE`)"
            )
        return cls(records)

    def sources(self, recording_id: str) -> list[tuple[str, str]]:
        """(model, prompt_version) pairs annotated for a recording."""
        return sorted((m, p) for (r, m, p) in self._stamps if r == recording_id)

    def _group(
        self, recording_id: str, model: str | None, prompt_version: str | None
    ) -> tuple[str, str, str] | None:
        cands = [
            (m, p)
            for (m, p) in self.sources(recording_id)
            if (model is None or m == model) and (prompt_version is None or p == prompt_version)
        ]
        if not cands:
            return None
        if len(cands) > 1:
            raise VlmError(
                f"recording {recording_id!r} has annotations from several sources {cands}; "
                "choose one with model= and prompt_version="
            )
        return (recording_id, *cands[0])

    def annotations(
        self, recording_id: str, model: str | None = None, prompt_version: str | None = None
    ) -> list[Annotation]:
        """Every successful annotation of a recording, in time order."""
        g = self._group(recording_id, model, prompt_version)
        return list(self._recs[g]) if g else []

    def lookup(
        self,
        recording_id: str,
        stamp_ns: int,
        model: str | None = None,
        prompt_version: str | None = None,
    ) -> HeldAnnotation | None:
        """The newest annotation at or before `stamp_ns` and its age; None before the first."""
        g = self._group(recording_id, model, prompt_version)
        if g is None:
            return None
        stamps = self._stamps[g]
        i = bisect.bisect_right(stamps, stamp_ns) - 1
        if i < 0:
            return None
        return HeldAnnotation(self._recs[g][i], stamp_ns - stamps[i])
