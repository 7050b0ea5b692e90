"""Logging of text panels: failure bookmarks on the timeline and the run's Markdown summary."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import rerun as rr

from vilam_viz.metrics.summary import Bookmark
from vilam_viz.viz.paths import FRAME_TIMELINE, ROS_TIME_TIMELINE

__all__ = ["log_bookmark", "log_bookmarks", "log_summary", "summary_markdown"]


def log_bookmark(rec: rr.RecordingStream, entity: str, text: str, *, level: str = "WARN") -> None:
    """A bookmark at the stream's current time (e.g. 'every candidate inadmissible', live)."""
    rec.log(entity, rr.TextLog(text, level=level))


def log_bookmarks(
    rec: rr.RecordingStream, entity: str, bookmarks: Sequence[Bookmark], *, level: str = "WARN"
) -> None:
    """Bookmarks found after the fact (worst frames), each at its own frame and time."""
    # Sent as columns with explicit times, so the stream's current time is left untouched.
    if not bookmarks:
        return
    frames = np.array([b.frame for b in bookmarks], dtype=np.int64)
    stamps = np.array([b.stamp_ns for b in bookmarks], dtype=np.int64)
    rec.send_columns(
        entity,
        indexes=[
            rr.TimeColumn(FRAME_TIMELINE, sequence=frames),
            rr.TimeColumn(ROS_TIME_TIMELINE, timestamp=stamps.astype("datetime64[ns]")),
        ],
        columns=rr.TextLog.columns(
            text=[b.text for b in bookmarks], level=[level] * len(bookmarks)
        ),
    )


def log_summary(rec: rr.RecordingStream, entity: str, markdown: str) -> None:
    """The run's summary as a static Markdown document (re-log to update it)."""
    rec.log(entity, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_markdown(
    summary: Mapping[str, Mapping[str, Any]],
    *,
    title: str = "Run summary",
    notes: Sequence[str] = (),
) -> str:
    """A Markdown table of per-frame summaries (as `FrameTable.summarize` returns them):
    metric | mean | median | worst value @ frame."""
    lines = [f"# {title}", ""]
    lines += [f"- {n}" for n in notes]
    if notes:
        lines.append("")
    lines += ["| metric | mean | median | worst | at frame |", "|---|---:|---:|---:|---:|"]
    for name, s in summary.items():
        worst = s.get("worst") or [{}]
        w0 = worst[0]
        lines.append(
            f"| {name} | {_fmt(s.get('mean'))} | {_fmt(s.get('median'))} | "
            f"{_fmt(w0.get('value'))} | {_fmt(w0.get('frame'))} |"
        )
    return "\n".join(lines) + "\n"
