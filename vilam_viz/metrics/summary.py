"""Per-frame metric tables and their JSON-ready summaries (mean, median, worst frames, bookmarks)."""

# A replay adds one row per frame (`FrameTable.add`); `summarize()` gives for each column the mean,
# median, extremes and the k worst frames with frame index and time, so `metrics.json` can list
# where to jump in the viewer. Missing values (None/NaN) are skipped and counted.

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = [
    "Bookmark",
    "FrameTable",
    "Worse",
    "json_safe",
    "summarize_series",
    "worse_direction",
]

Worse = Literal["high", "low"]
# Columns whose name ends with one of these are agreement scores: low values are the bad frames.
LOW_IS_WORSE_SUFFIXES = ("cosine", "ssim", "success")


def worse_direction(name: str, overrides: Mapping[str, Worse] | None = None) -> Worse:
    """Which end of a column is bad: `overrides[name]`, else 'low' for agreement scores
    (names ending in cosine/ssim/success), else 'high' (errors, distances, latencies)."""
    if overrides and name in overrides:
        return overrides[name]
    return "low" if name.rsplit("/", 1)[-1].endswith(LOW_IS_WORSE_SUFFIXES) else "high"


def json_safe(obj: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays to Python, NaN/inf to None, dataclasses to dicts."""
    t = type(obj)  # the common plain types first (a frame's columns: ~100 floats a line)
    if t is float:
        return obj if math.isfinite(obj) else None
    if t is int or t is str or obj is None:
        return obj
    if t is dict:
        return {str(k): json_safe(v) for k, v in obj.items()}
    if t is list:
        return [json_safe(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return json_safe(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


@dataclass(frozen=True)
class Bookmark:
    """A frame worth jumping to in the viewer (logged to `/bookmarks`, listed in metrics.json)."""

    frame: int
    stamp_ns: int
    time_s: float  # since the first frame of the run
    kind: str  # e.g. "command_disagreement", "student_missed_target", "all_inadmissible"
    metric: str  # the column that triggered it
    value: float | None
    text: str

    def to_dict(self) -> dict[str, Any]:
        """The bookmark as JSON-ready values."""
        return dict(json_safe(self))


def summarize_series(
    values: np.ndarray,
    frames: np.ndarray,
    stamps_ns: np.ndarray,
    *,
    worse: Worse = "high",
    k: int = 5,
    t0_ns: int | None = None,
) -> dict[str, Any]:
    """Mean, median, std, min, max, count of the finite values and the `k` worst frames.

    Each worst frame is {frame, stamp_ns, time_s, value}; time_s counts from `t0_ns` (default the
    first stamp). Everything is JSON-serialisable (None where no finite value exists).
    """
    v = np.asarray(values, dtype=np.float64)
    f = np.asarray(frames, dtype=np.int64)
    s = np.asarray(stamps_ns, dtype=np.int64)
    if not (len(v) == len(f) == len(s)):
        raise ValueError(
            f"values, frames and stamps differ in length: {len(v)}, {len(f)}, {len(s)}"
        )
    ok = np.isfinite(v)
    t0 = int(t0_ns) if t0_ns is not None else (int(s[0]) if len(s) else 0)
    out: dict[str, Any] = {"count": int(ok.sum()), "missing": int((~ok).sum())}
    if not ok.any():
        out.update(mean=None, median=None, std=None, min=None, max=None, worst=[])
        return out
    fv, ff, fs = v[ok], f[ok], s[ok]
    order = np.argsort(-fv if worse == "high" else fv, kind="stable")[:k]
    out.update(
        mean=float(np.mean(fv)),
        median=float(np.median(fv)),
        std=float(np.std(fv)),
        min=float(np.min(fv)),
        max=float(np.max(fv)),
        worse=worse,
        worst=[
            {
                "frame": int(ff[i]),
                "stamp_ns": int(fs[i]),
                "time_s": (int(fs[i]) - t0) * 1e-9,
                "value": float(fv[i]),
            }
            for i in order
        ],
    )
    return out


class FrameTable:
    """Column store of per-frame metrics: one `add` per frame, columns may appear late.

    Memory grows by one float per column per frame (a few MB for hours of replay), which is what
    a per-run summary needs; images and maps are never stored here.
    """

    def __init__(self) -> None:
        self.frames: list[int] = []
        self.stamps_ns: list[int] = []
        self._cols: dict[str, list[float]] = {}
        self._row_of: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self.frames)

    def add(self, frame: int, stamp_ns: int, values: Mapping[str, float | None]) -> None:
        """Append one frame; a column absent from `values` (or None) is NaN at that frame."""
        n = len(self.frames)
        self._row_of[int(frame)] = n
        self.frames.append(int(frame))
        self.stamps_ns.append(int(stamp_ns))
        for name, value in values.items():
            col = self._cols.setdefault(name, [math.nan] * n)
            col.append(math.nan if value is None else float(value))
        for col in self._cols.values():
            if len(col) == n:
                col.append(math.nan)

    def set(self, frame: int, name: str, value: float | None) -> None:
        """Fill in a value after the fact (e.g. an open-loop Fréchet known only frames later)."""
        try:
            i = self._row_of[int(frame)]
        except KeyError as err:
            raise KeyError(f"frame {frame} is not in the table") from err
        col = self._cols.setdefault(name, [math.nan] * len(self.frames))
        col[i] = math.nan if value is None else float(value)

    @property
    def names(self) -> list[str]:
        """The column names, in the order they were first added."""
        return list(self._cols)

    def column(self, name: str) -> np.ndarray:
        """One column as float64 (NaN where a frame had no value)."""
        return np.asarray(self._cols[name], dtype=np.float64)

    def columns(self) -> dict[str, np.ndarray]:
        """Every column by name."""
        return {k: self.column(k) for k in self._cols}

    def rows(self) -> Iterable[dict[str, Any]]:
        """One JSON-ready dict per frame (frame, stamp_ns, then every column)."""
        for i, (f, s) in enumerate(zip(self.frames, self.stamps_ns, strict=True)):
            row: dict[str, Any] = {"frame": f, "stamp_ns": s}
            row.update({k: json_safe(c[i]) for k, c in self._cols.items()})
            yield row

    def summarize(
        self, *, k: int = 5, worse: Mapping[str, Worse] | None = None
    ) -> dict[str, dict[str, Any]]:
        """`summarize_series` of every column, keyed by column name."""
        f = np.asarray(self.frames, dtype=np.int64)
        s = np.asarray(self.stamps_ns, dtype=np.int64)
        return {
            name: summarize_series(self.column(name), f, s, worse=worse_direction(name, worse), k=k)
            for name in self._cols
        }

    def bookmarks(
        self,
        specs: Sequence[tuple[str, str, float | None]],
        *,
        k: int = 5,
        worse: Mapping[str, Worse] | None = None,
    ) -> list[Bookmark]:
        """Bookmarks for the k worst frames of each (column, kind, threshold) in `specs`.

        A frame is listed only when it is beyond `threshold` (on the bad side) if one is given.
        Sorted by frame so the text log reads in time order.
        """
        f = np.asarray(self.frames, dtype=np.int64)
        s = np.asarray(self.stamps_ns, dtype=np.int64)
        t0 = int(s[0]) if len(s) else 0
        out: list[Bookmark] = []
        for name, kind, threshold in specs:
            if name not in self._cols:
                continue
            direction = worse_direction(name, worse)
            summary = summarize_series(self.column(name), f, s, worse=direction, k=k, t0_ns=t0)
            for w in summary["worst"]:
                value = w["value"]
                if threshold is not None and (
                    value <= threshold if direction == "high" else value >= threshold
                ):
                    continue
                out.append(
                    Bookmark(
                        frame=w["frame"],
                        stamp_ns=w["stamp_ns"],
                        time_s=w["time_s"],
                        kind=kind,
                        metric=name,
                        value=value,
                        text=f"{kind}: {name} = {value:.3g} at frame {w['frame']} (t = {w['time_s']:.2f} s)",
                    )
                )
        return sorted(out, key=lambda b: (b.frame, b.kind))
